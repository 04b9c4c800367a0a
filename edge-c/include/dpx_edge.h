/* dpx-edge's C API, generated from edge-c/src/lib.rs by cbindgen: do not edit. */

#ifndef DPX_EDGE_H
#define DPX_EDGE_H

#include <stdarg.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

/**
 * The native f32 kernels: what the trainer trained (`dpx_decider_open`'s
 * `backend`).
 */
#define DPX_BACKEND_NATIVE_F32 0

/**
 * The native int8 kernels (needs an int8 bundle).
 */
#define DPX_BACKEND_NATIVE_INT8 1

/**
 * What a call of this API did.
 */
typedef enum DpxStatus {
  /**
   * Done.
   */
  DPX_STATUS_OK = 0,
  /**
   * The observation or goal length is not the bundle's.
   */
  DPX_STATUS_BAD_LENGTH = 2,
  /**
   * The observation or goal holds NaN or Inf.
   */
  DPX_STATUS_NON_FINITE = 3,
  /**
   * `n` is above 64.
   */
  DPX_STATUS_BAD_N = 4,
  /**
   * `select` is not 0 or 1.
   */
  DPX_STATUS_BAD_SELECT = 5,
  /**
   * The networks gave NaN or Inf, or dpx failed (a bug).
   */
  DPX_STATUS_INTERNAL = 6,
  /**
   * A pointer that must not be null was.
   */
  DPX_STATUS_NULL_POINTER = 16,
  /**
   * The bundle folder's path is not UTF-8.
   */
  DPX_STATUS_BAD_PATH = 17,
  /**
   * The bundle was refused: unreadable, edited, truncated, of another
   * schema or too large for this build (the message says which).
   */
  DPX_STATUS_BUNDLE_REFUSED = 18,
  /**
   * The action buffer is shorter than the bundle's action.
   */
  DPX_STATUS_BUFFER_TOO_SMALL = 19,
  /**
   * `backend` is not one of `DPX_BACKEND_*`.
   */
  DPX_STATUS_BAD_BACKEND = 20,
} DpxStatus;

/**
 * A loaded bundle and its static decision buffers (opaque to C).
 */
typedef struct DpxDecider DpxDecider;

/**
 * What a bundle takes and answers.
 */
typedef struct DpxInfo {
  /**
   * Observation values a decision takes.
   */
  uint32_t obs_dim;
  /**
   * Goal values a decision takes.
   */
  uint32_t goal_dim;
  /**
   * Action values a decision writes.
   */
  uint32_t action_dim;
  /**
   * Candidates of a decision with `n = 0`.
   */
  uint32_t default_n;
  /**
   * The largest `n`.
   */
  uint32_t max_n;
} DpxInfo;

/**
 * One decision's outcome beside its action.
 */
typedef struct DpxDecision {
  /**
   * Index of the chosen candidate in `0..n`.
   */
  uint32_t chosen;
  /**
   * Candidates used.
   */
  uint32_t n;
  /**
   * The chosen candidate's value (the critic members' minimum); NaN
   * when the critic was not asked (`n = 1`, or `select = 1`).
   */
  float score;
  /**
   * Action values written.
   */
  uint32_t action_len;
} DpxDecision;

#ifdef __cplusplus
extern "C" {
#endif // __cplusplus

/**
 * Loads and verifies the bundle in the folder `bundle_dir` (manifest,
 * every file's size and SHA-256, the weights against the networks) and
 * builds `backend` (`DPX_BACKEND_NATIVE_F32` or `DPX_BACKEND_NATIVE_INT8`)
 * on the fastest kernel path of this CPU. On success `*out` is a decider to
 * pass to `dpx_decide` and, once, to `dpx_decider_close`; on failure
 * `*out` is null and `error` (`error_cap` bytes, or null) says why.
 *
 * # Safety
 * `bundle_dir` is a NUL-terminated string, `out` writable, `error` null or
 * `error_cap` writable bytes.
 */
enum DpxStatus dpx_decider_open(const char *bundle_dir,
                                uint32_t backend,
                                struct DpxDecider **out,
                                char *error,
                                size_t error_cap);

/**
 * What the decider's bundle takes and answers, into `*info`.
 *
 * # Safety
 * `decider` comes from `dpx_decider_open` and is not closed; `info` is
 * writable.
 */
enum DpxStatus dpx_decider_info(const struct DpxDecider *decider, struct DpxInfo *info);

/**
 * One decision: the critic's pick (`select = 0`) or a uniform pick
 * (`select = 1`) among `n` candidates (0: the bundle's default) drawn
 * from noise stream `noise_key`, for `obs` (`obs_len` values) and `goal`
 * (`goal_len`). Writes the action into `action` (`action_cap` values, at
 * least the bundle's action) and the rest into `*decision`. Allocates
 * nothing; the same arguments give the same answer.
 *
 * # Safety
 * `decider` comes from `dpx_decider_open`, is not closed and is used by
 * one thread at a time; `obs`, `goal` and `action` point to their lengths
 * of floats; `decision` is writable.
 */
enum DpxStatus dpx_decide(struct DpxDecider *decider,
                          const float *obs,
                          uint32_t obs_len,
                          const float *goal,
                          uint32_t goal_len,
                          uint32_t n,
                          uint32_t select,
                          uint64_t noise_key,
                          float *action,
                          uint32_t action_cap,
                          struct DpxDecision *decision);

/**
 * Frees a decider; null is ignored.
 *
 * # Safety
 * `decider` comes from `dpx_decider_open` and is closed once.
 */
void dpx_decider_close(struct DpxDecider *decider);

/**
 * The name of status code `status` as docs/wire.md spells it (`"Ok"`,
 * `"BadLength"`, ...; `"Unknown"` for a code that is none), a static
 * NUL-terminated string. It takes the code as an integer, so that any
 * value C passes is defined.
 */
const char *dpx_status_name(uint32_t status);

#ifdef __cplusplus
}  // extern "C"
#endif  // __cplusplus

#endif  /* DPX_EDGE_H */
