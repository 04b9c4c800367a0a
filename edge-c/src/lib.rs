//! dpx's decision for C and C++ programs, in their own process: a
//! ros2_control controller or a robot's firmware on an OS loads and verifies
//! a bundle once, then decides into buffers it owns, with no allocation per
//! decision and no iceoryx2 in between. The header, `include/dpx_edge.h`,
//! is generated from this file by cbindgen (test `the_header_is_generated`
//! fails when it is stale; `DPX_BLESS=1` rewrites it), and
//! `examples/decide.c` is a complete program.
//!
//! Statuses share the wire's codes where they mean the same (docs/wire.md);
//! a panic never crosses into C: it is caught and answered
//! `DPX_STATUS_INTERNAL`.
#![deny(missing_docs)]

use dpx_edge::bundle::{EdgeBackend, LoadedBackend};
use dpx_edge::kernel::Isa;
use dpx_edge::{DecideError, Reranker};
use dpx_shared::wire::MAX_N;
use dpx_shared::Selection;
use std::ffi::{c_char, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// What a call of this API did.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DpxStatus {
    /// Done.
    Ok = 0,
    /// The observation or goal length is not the bundle's.
    BadLength = 2,
    /// The observation or goal holds NaN or Inf.
    NonFinite = 3,
    /// `n` is above 64.
    BadN = 4,
    /// `select` is not 0 or 1.
    BadSelect = 5,
    /// The networks gave NaN or Inf, or dpx failed (a bug).
    Internal = 6,
    /// A pointer that must not be null was.
    NullPointer = 16,
    /// The bundle folder's path is not UTF-8.
    BadPath = 17,
    /// The bundle was refused: unreadable, edited, truncated, of another
    /// schema or too large for this build (the message says which).
    BundleRefused = 18,
    /// The action buffer is shorter than the bundle's action.
    BufferTooSmall = 19,
    /// `backend` is not one of `DPX_BACKEND_*`.
    BadBackend = 20,
}

/// The native f32 kernels: what the trainer trained (`dpx_decider_open`'s
/// `backend`).
pub const DPX_BACKEND_NATIVE_F32: u32 = 0;
/// The native int8 kernels (needs an int8 bundle).
pub const DPX_BACKEND_NATIVE_INT8: u32 = 1;

/// What a bundle takes and answers.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DpxInfo {
    /// Observation values a decision takes.
    pub obs_dim: u32,
    /// Goal values a decision takes.
    pub goal_dim: u32,
    /// Action values a decision writes.
    pub action_dim: u32,
    /// Candidates of a decision with `n = 0`.
    pub default_n: u32,
    /// The largest `n`.
    pub max_n: u32,
}

/// One decision's outcome beside its action.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DpxDecision {
    /// Index of the chosen candidate in `0..n`.
    pub chosen: u32,
    /// Candidates used.
    pub n: u32,
    /// The chosen candidate's value (the critic members' minimum); NaN
    /// when the critic was not asked (`n = 1`, or `select = 1`).
    pub score: f32,
    /// Action values written.
    pub action_len: u32,
}

/// A loaded bundle and its static decision buffers (opaque to C).
pub struct DpxDecider {
    backend: LoadedBackend,
    reranker: Box<Reranker<MAX_N>>,
}

/// Writes `message` into `buf` (`cap` bytes), truncated and NUL-terminated.
///
/// # Safety
/// `buf` is null or points to `cap` writable bytes.
unsafe fn write_message(buf: *mut c_char, cap: usize, message: &str) {
    if buf.is_null() || cap == 0 {
        return;
    }
    let len = message.len().min(cap - 1);
    // SAFETY: `buf` has `cap > len` writable bytes (the caller's promise).
    unsafe {
        std::ptr::copy_nonoverlapping(message.as_ptr().cast(), buf, len);
        *buf.add(len) = 0;
    }
}

/// Loads and verifies the bundle in the folder `bundle_dir` (manifest,
/// every file's size and SHA-256, the weights against the networks) and
/// builds `backend` (`DPX_BACKEND_NATIVE_F32` or `DPX_BACKEND_NATIVE_INT8`)
/// on the fastest kernel path of this CPU. On success `*out` is a decider to
/// pass to `dpx_decide` and, once, to `dpx_decider_close`; on failure
/// `*out` is null and `error` (`error_cap` bytes, or null) says why.
///
/// # Safety
/// `bundle_dir` is a NUL-terminated string, `out` writable, `error` null or
/// `error_cap` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn dpx_decider_open(
    bundle_dir: *const c_char,
    backend: u32,
    out: *mut *mut DpxDecider,
    error: *mut c_char,
    error_cap: usize,
) -> DpxStatus {
    if out.is_null() {
        return DpxStatus::NullPointer;
    }
    // SAFETY: `out` is writable (the caller's promise, and not null).
    unsafe { *out = std::ptr::null_mut() };
    if bundle_dir.is_null() {
        return DpxStatus::NullPointer;
    }
    let which = match backend {
        DPX_BACKEND_NATIVE_F32 => EdgeBackend::NativeF32,
        DPX_BACKEND_NATIVE_INT8 => EdgeBackend::NativeInt8,
        _ => return DpxStatus::BadBackend,
    };
    // SAFETY: a NUL-terminated string (the caller's promise).
    let Ok(dir) = unsafe { CStr::from_ptr(bundle_dir) }.to_str() else {
        return DpxStatus::BadPath;
    };
    let opened = catch_unwind(|| {
        let backend = LoadedBackend::load(std::path::Path::new(dir), which, Isa::detect())
            .map_err(|e| e.to_string())?;
        let reranker =
            Box::new(Reranker::new(&backend.bundle().manifest).map_err(|e| e.to_string())?);
        Ok::<_, String>(DpxDecider { backend, reranker })
    });
    match opened {
        Ok(Ok(decider)) => {
            // SAFETY: `out` is writable (checked above).
            unsafe { *out = Box::into_raw(Box::new(decider)) };
            DpxStatus::Ok
        }
        Ok(Err(message)) => {
            // SAFETY: `error` is null or `error_cap` writable bytes.
            unsafe { write_message(error, error_cap, &message) };
            DpxStatus::BundleRefused
        }
        Err(_) => DpxStatus::Internal,
    }
}

/// What the decider's bundle takes and answers, into `*info`.
///
/// # Safety
/// `decider` comes from `dpx_decider_open` and is not closed; `info` is
/// writable.
#[no_mangle]
pub unsafe extern "C" fn dpx_decider_info(
    decider: *const DpxDecider,
    info: *mut DpxInfo,
) -> DpxStatus {
    // SAFETY: the caller's promises; null is refused.
    let (Some(d), Some(info)) = (unsafe { decider.as_ref() }, unsafe { info.as_mut() }) else {
        return DpxStatus::NullPointer;
    };
    let m = &d.backend.bundle().manifest;
    *info = DpxInfo {
        obs_dim: m.obs_dim,
        goal_dim: m.goal_dim,
        action_dim: m.action_dim,
        default_n: m.default_n,
        max_n: MAX_N as u32,
    };
    DpxStatus::Ok
}

/// One decision: the critic's pick (`select = 0`) or a uniform pick
/// (`select = 1`) among `n` candidates (0: the bundle's default) drawn
/// from noise stream `noise_key`, for `obs` (`obs_len` values) and `goal`
/// (`goal_len`). Writes the action into `action` (`action_cap` values, at
/// least the bundle's action) and the rest into `*decision`. Allocates
/// nothing; the same arguments give the same answer.
///
/// # Safety
/// `decider` comes from `dpx_decider_open`, is not closed and is used by
/// one thread at a time; `obs`, `goal` and `action` point to their lengths
/// of floats; `decision` is writable.
#[no_mangle]
#[allow(clippy::too_many_arguments)]
pub unsafe extern "C" fn dpx_decide(
    decider: *mut DpxDecider,
    obs: *const f32,
    obs_len: u32,
    goal: *const f32,
    goal_len: u32,
    n: u32,
    select: u32,
    noise_key: u64,
    action: *mut f32,
    action_cap: u32,
    decision: *mut DpxDecision,
) -> DpxStatus {
    // SAFETY: the caller's promises; null is refused.
    let (Some(d), Some(out)) = (unsafe { decider.as_mut() }, unsafe { decision.as_mut() }) else {
        return DpxStatus::NullPointer;
    };
    if obs.is_null() || goal.is_null() || action.is_null() {
        return DpxStatus::NullPointer;
    }
    let m = &d.backend.bundle().manifest;
    if action_cap < m.action_dim {
        return DpxStatus::BufferTooSmall;
    }
    let n = if n == 0 { m.default_n } else { n } as usize;
    let Some(select) = Selection::from_u32(select) else {
        return DpxStatus::BadSelect;
    };
    // SAFETY: the buffers hold their lengths (the caller's promise).
    let (obs, goal, action) = unsafe {
        (
            std::slice::from_raw_parts(obs, obs_len as usize),
            std::slice::from_raw_parts(goal, goal_len as usize),
            std::slice::from_raw_parts_mut(action, action_cap as usize),
        )
    };
    let decided = catch_unwind(AssertUnwindSafe(|| {
        d.reranker
            .decide(&mut d.backend, obs, goal, n, select, noise_key)
    }));
    match decided {
        Ok(Ok(decided)) => {
            let a = decided.action();
            action[..a.len()].copy_from_slice(a);
            *out = DpxDecision {
                chosen: decided.chosen as u32,
                n: decided.n as u32,
                score: decided.score,
                action_len: a.len() as u32,
            };
            DpxStatus::Ok
        }
        Ok(Err(DecideError::BadLength)) => DpxStatus::BadLength,
        Ok(Err(DecideError::NonFinite)) => DpxStatus::NonFinite,
        Ok(Err(DecideError::BadN)) => DpxStatus::BadN,
        Ok(Err(DecideError::NonFiniteOutput | DecideError::Backend(_))) | Err(_) => {
            DpxStatus::Internal
        }
    }
}

/// Frees a decider; null is ignored.
///
/// # Safety
/// `decider` comes from `dpx_decider_open` and is closed once.
#[no_mangle]
pub unsafe extern "C" fn dpx_decider_close(decider: *mut DpxDecider) {
    if !decider.is_null() {
        // SAFETY: made by Box::into_raw in dpx_decider_open, closed once.
        drop(unsafe { Box::from_raw(decider) });
    }
}

/// The name of status code `status` as docs/wire.md spells it (`"Ok"`,
/// `"BadLength"`, ...; `"Unknown"` for a code that is none), a static
/// NUL-terminated string. It takes the code as an integer, so that any
/// value C passes is defined.
#[no_mangle]
pub extern "C" fn dpx_status_name(status: u32) -> *const c_char {
    use DpxStatus as S;
    let name: &'static CStr = match status {
        s if s == S::Ok as u32 => c"Ok",
        s if s == S::BadLength as u32 => c"BadLength",
        s if s == S::NonFinite as u32 => c"NonFinite",
        s if s == S::BadN as u32 => c"BadN",
        s if s == S::BadSelect as u32 => c"BadSelect",
        s if s == S::Internal as u32 => c"Internal",
        s if s == S::NullPointer as u32 => c"NullPointer",
        s if s == S::BadPath as u32 => c"BadPath",
        s if s == S::BundleRefused as u32 => c"BundleRefused",
        s if s == S::BufferTooSmall as u32 => c"BufferTooSmall",
        s if s == S::BadBackend as u32 => c"BadBackend",
        _ => c"Unknown",
    };
    name.as_ptr()
}
