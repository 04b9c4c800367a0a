/* A C program that decides in its own process with dpx: it opens a bundle,
 * decides for fixed contexts, prints each pick, and counts the heap
 * allocations the decisions made (none).
 *
 *   cargo build --release -p dpx-edge-c
 *   cc -O2 -Iedge-c/include edge-c/examples/decide.c -Ltarget/release -ldpx_edge_c -o decide
 *   LD_LIBRARY_PATH=target/release ./decide models/pointmaze-medium 100 [int8]
 */
#include "dpx_edge.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Every allocation of the process, the library's included, counted: the
 * program defines the allocator's entry points, which the dynamic linker
 * gives the library too, and passes each to glibc's own. */
extern void *__libc_malloc(size_t size);
extern void *__libc_calloc(size_t count, size_t size);
extern void *__libc_realloc(void *ptr, size_t size);
extern void *__libc_memalign(size_t align, size_t size);
static unsigned long allocations = 0;

void *malloc(size_t size) {
    allocations++;
    return __libc_malloc(size);
}

void *calloc(size_t count, size_t size) {
    allocations++;
    return __libc_calloc(count, size);
}

void *realloc(void *ptr, size_t size) {
    allocations++;
    return __libc_realloc(ptr, size);
}

int posix_memalign(void **ptr, size_t align, size_t size) {
    allocations++;
    *ptr = __libc_memalign(align, size);
    return *ptr ? 0 : 12; /* ENOMEM */
}

void *aligned_alloc(size_t align, size_t size) {
    allocations++;
    return __libc_memalign(align, size);
}

/* Context k's value i: spread over the point maze, the same for every run. */
static float context_value(unsigned k, unsigned i, unsigned salt) {
    return 1.0f + (float)((k * 7u + i * 3u + salt * 5u) % 19u);
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: %s BUNDLE_DIR DECISIONS [int8]\n", argv[0]);
        return 2;
    }
    unsigned decisions = (unsigned)strtoul(argv[2], NULL, 10);
    uint32_t backend = argc > 3 && strcmp(argv[3], "int8") == 0 ? DPX_BACKEND_NATIVE_INT8
                                                                  : DPX_BACKEND_NATIVE_F32;
    char error[512];
    DpxDecider *decider = NULL;
    unsigned long opening = allocations;
    DpxStatus status = dpx_decider_open(argv[1], backend, &decider, error, sizeof error);
    opening = allocations - opening;
    if (status != DPX_STATUS_OK) {
        fprintf(stderr, "%s: %s: %s\n", argv[1], dpx_status_name(status), error);
        return 1;
    }
    DpxInfo info;
    dpx_decider_info(decider, &info);
    printf("observation %u, goal %u, action %u, N %u by default\n", info.obs_dim, info.goal_dim,
           info.action_dim, info.default_n);
    /* Loading allocates (the bundle, the buffers): proof that the count counts. */
    printf("allocations while opening: %s\n", opening > 0 ? "some" : "none");

    float obs[64], goal[64], action[16];
    unsigned long during = 0;
    for (unsigned k = 0; k < decisions; k++) {
        for (unsigned i = 0; i < info.obs_dim; i++) obs[i] = context_value(k, i, 0);
        for (unsigned i = 0; i < info.goal_dim; i++) goal[i] = context_value(k, i, 1);
        DpxDecision d;
        unsigned long before = allocations;
        status = dpx_decide(decider, obs, info.obs_dim, goal, info.goal_dim, 0, 0, k, action, 16, &d);
        during += allocations - before;
        if (status != DPX_STATUS_OK) {
            fprintf(stderr, "decision %u: %s\n", k, dpx_status_name(status));
            return 1;
        }
        printf("decision %u: candidate %u of %u, value %.9g, action", k, d.chosen, d.n, d.score);
        for (unsigned i = 0; i < d.action_len; i++) printf(" %.9g", action[i]);
        printf("\n");
    }
    /* A refusal, with the wire's status for it. */
    DpxDecision d;
    status = dpx_decide(decider, obs, info.obs_dim + 1, goal, info.goal_dim, 0, 0, 0, action, 16, &d);
    printf("a wrong observation length: %s\n", dpx_status_name(status));
    printf("allocations during %u decisions: %lu\n", decisions, during);
    dpx_decider_close(decider);
    return 0;
}
