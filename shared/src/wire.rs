//! Wire types of the decision service: one request, one response, both
//! `#[repr(C)]` with fixed capacities and explicit lengths, so that a Python
//! ctypes struct (or C++) with the same name, size and alignment can open the
//! same iceoryx2 service. With the `ipc` feature they derive `ZeroCopySend`.

#[cfg(feature = "ipc")]
use iceoryx2_bb_derive_macros::ZeroCopySend;
#[cfg(feature = "ipc")]
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::manifest::{MAX_ACTION, MAX_DIM};

/// Version of the wire layout; a request with another version is refused.
pub const WIRE_VERSION: u32 = 3;
/// Largest number of candidates a request may ask for.
pub const MAX_N: usize = 64;

/// [`DecisionRequest::flags`] bit: answer with the largest N up to the
/// request's whose decision the server expects to finish before the
/// deadline, rather than refusing it as [`Status::WouldMiss`]; the
/// response's `n` says which N it used.
pub const FIT_DEADLINE: u32 = 1;

/// How the served decision picks among the candidates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Selection {
    /// The critic's argmax of min over the ensemble (the method).
    Critic = 0,
    /// A uniform pick among the same candidates (the control).
    Random = 1,
}

impl Selection {
    /// Decodes the wire value.
    pub const fn from_u32(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Critic),
            1 => Some(Self::Random),
            _ => None,
        }
    }
}

/// Outcome of a request, carried in [`DecisionResponse::status`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Status {
    /// The action is valid.
    Ok = 0,
    /// `version` is not [`WIRE_VERSION`], or `flags` has a bit this version
    /// does not define.
    BadVersion = 1,
    /// `obs_len` or `goal_len` differs from the bundle's dims.
    BadLength = 2,
    /// The observation or goal holds NaN or Inf.
    NonFinite = 3,
    /// `n` exceeds the server's capacity.
    BadN = 4,
    /// `select` is not a known [`Selection`].
    BadSelect = 5,
    /// The server failed to compute (backend error).
    Internal = 6,
    /// `deadline_ns` had passed when the server took the request; nothing
    /// was computed.
    DeadlinePassed = 7,
    /// Even the fastest of the server's recent decisions at this N took
    /// longer than the time left before `deadline_ns`; nothing was computed
    /// (answered at once, so that the client can fall back in time).
    WouldMiss = 8,
    /// The action is valid but was finished after `deadline_ns`.
    Late = 9,
}

impl Status {
    /// Decodes the wire value; unknown codes read as `Internal`.
    pub const fn from_u32(v: u32) -> Self {
        match v {
            0 => Self::Ok,
            1 => Self::BadVersion,
            2 => Self::BadLength,
            3 => Self::NonFinite,
            4 => Self::BadN,
            5 => Self::BadSelect,
            7 => Self::DeadlinePassed,
            8 => Self::WouldMiss,
            9 => Self::Late,
            _ => Self::Internal,
        }
    }
}

/// A decision request: observation, goal, N and the noise stream to use.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend), type_name("DpxDecisionRequest"))]
pub struct DecisionRequest {
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// Valid entries of `obs`.
    pub obs_len: u32,
    /// Valid entries of `goal`.
    pub goal_len: u32,
    /// Number of candidates; 0 means the bundle's default N.
    pub n: u32,
    /// [`Selection`] as u32.
    pub select: u32,
    /// [`FIT_DEADLINE`] or 0; any other bit is answered [`Status::BadVersion`].
    pub flags: u32,
    /// Echoed in the response so that the client can match it.
    pub seq: u64,
    /// Stream of the candidate noise (see [`crate::noise`]).
    pub noise_key: u64,
    /// When the answer stops being useful: `CLOCK_MONOTONIC` time in
    /// nanoseconds (the clock every process on the machine shares); 0 for
    /// no deadline.
    pub deadline_ns: u64,
    /// Observation, first `obs_len` entries valid.
    pub obs: [f32; MAX_DIM],
    /// Goal, first `goal_len` entries valid.
    pub goal: [f32; MAX_DIM],
}

/// The answer to one [`DecisionRequest`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
#[cfg_attr(
    feature = "ipc",
    derive(ZeroCopySend),
    type_name("DpxDecisionResponse")
)]
pub struct DecisionResponse {
    /// [`WIRE_VERSION`].
    pub version: u32,
    /// [`Status`] as u32; `action` is meaningful only for `Ok`.
    pub status: u32,
    /// The request's `seq`.
    pub seq: u64,
    /// Valid entries of `action`.
    pub action_len: u32,
    /// Index of the chosen candidate.
    pub chosen: u32,
    /// Number of candidates actually used.
    pub n: u32,
    /// Aggregated critic output of the chosen candidate (min over the ensemble).
    pub score: f32,
    /// Time the server spent deciding, in nanoseconds.
    pub compute_ns: u64,
    /// The action, first `action_len` entries valid, each in `[-1, 1]`.
    pub action: [f32; MAX_ACTION],
}

impl DecisionRequest {
    /// A request for `obs` and `goal`; fails if either exceeds [`MAX_DIM`].
    pub fn new(
        seq: u64,
        obs: &[f32],
        goal: &[f32],
        n: u32,
        select: Selection,
        noise_key: u64,
    ) -> Option<Self> {
        if obs.len() > MAX_DIM || goal.len() > MAX_DIM {
            return None;
        }
        let mut r = Self {
            version: WIRE_VERSION,
            obs_len: obs.len() as u32,
            goal_len: goal.len() as u32,
            n,
            select: select as u32,
            flags: 0,
            seq,
            noise_key,
            deadline_ns: 0,
            obs: [0.0; MAX_DIM],
            goal: [0.0; MAX_DIM],
        };
        r.obs[..obs.len()].copy_from_slice(obs);
        r.goal[..goal.len()].copy_from_slice(goal);
        Some(r)
    }

    /// The same request asking for the largest N up to its `n` whose
    /// decision the server expects to finish before the deadline
    /// ([`FIT_DEADLINE`]).
    pub const fn fitting(mut self) -> Self {
        self.flags |= FIT_DEADLINE;
        self
    }

    /// The same request with a deadline (`CLOCK_MONOTONIC` nanoseconds).
    pub const fn with_deadline(mut self, deadline_ns: u64) -> Self {
        self.deadline_ns = deadline_ns;
        self
    }

    /// Checks the request against a bundle's dims and the server's largest N.
    pub fn validate(
        &self,
        obs_dim: usize,
        goal_dim: usize,
        default_n: usize,
        max_n: usize,
    ) -> Result<Checked, Status> {
        if self.version != WIRE_VERSION || self.flags & !FIT_DEADLINE != 0 {
            return Err(Status::BadVersion);
        }
        if self.obs_len as usize != obs_dim || self.goal_len as usize != goal_dim {
            return Err(Status::BadLength);
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !finite(&self.obs[..obs_dim]) || !finite(&self.goal[..goal_dim]) {
            return Err(Status::NonFinite);
        }
        let n = if self.n == 0 {
            default_n
        } else {
            self.n as usize
        };
        if n > max_n {
            return Err(Status::BadN);
        }
        let select = Selection::from_u32(self.select).ok_or(Status::BadSelect)?;
        Ok(Checked {
            select,
            n,
            fit: self.flags & FIT_DEADLINE != 0,
        })
    }
}

/// What a valid [`DecisionRequest`] asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Checked {
    /// How to pick.
    pub select: Selection,
    /// Candidates (the bundle's default for a request with `n = 0`), or with
    /// `fit` the most candidates.
    pub n: usize,
    /// Whether the server may use fewer candidates to meet the deadline.
    pub fit: bool,
}

impl DecisionResponse {
    /// A response carrying only a status (no action).
    pub const fn status_only(seq: u64, status: Status) -> Self {
        Self {
            version: WIRE_VERSION,
            status: status as u32,
            seq,
            action_len: 0,
            chosen: 0,
            n: 0,
            score: 0.0,
            compute_ns: 0,
            action: [0.0; MAX_ACTION],
        }
    }

    /// The status, decoded.
    pub const fn status(&self) -> Status {
        Status::from_u32(self.status)
    }

    /// The action's `action_len` values; none when a peer wrote a length
    /// the wire cannot carry.
    pub fn action(&self) -> Option<&[f32]> {
        self.action.get(..self.action_len as usize)
    }
}

// The layout is a contract with other languages: pin it.
const _: () = assert!(core::mem::size_of::<DecisionRequest>() == 48 + 2 * 4 * MAX_DIM);
const _: () = assert!(core::mem::size_of::<DecisionResponse>() == 40 + 4 * MAX_ACTION);
const _: () = assert!(core::mem::align_of::<DecisionRequest>() == 8);

#[cfg(test)]
mod tests {
    use super::*;

    fn req() -> DecisionRequest {
        DecisionRequest::new(9, &[1.0, 2.0], &[3.0, 4.0], 16, Selection::Critic, 5).unwrap()
    }

    #[test]
    fn valid_request_passes() {
        let checked = |n, fit| Checked {
            select: Selection::Critic,
            n,
            fit,
        };
        assert_eq!(req().validate(2, 2, 16, 64), Ok(checked(16, false)));
        let mut r = req();
        r.n = 0;
        assert_eq!(r.validate(2, 2, 8, 64), Ok(checked(8, false)));
        assert_eq!(req().fitting().validate(2, 2, 8, 64), Ok(checked(16, true)));
    }

    #[test]
    fn every_bad_field_has_its_status() {
        let mut r = req();
        r.version = 99;
        assert_eq!(r.validate(2, 2, 16, 64), Err(Status::BadVersion));
        let mut r = req();
        r.flags = 2;
        assert_eq!(r.validate(2, 2, 16, 64), Err(Status::BadVersion));
        r.flags = FIT_DEADLINE | 4;
        assert_eq!(r.validate(2, 2, 16, 64), Err(Status::BadVersion));
        assert_eq!(req().validate(3, 2, 16, 64), Err(Status::BadLength));
        let mut r = req();
        r.goal[1] = f32::NAN;
        assert_eq!(r.validate(2, 2, 16, 64), Err(Status::NonFinite));
        let mut r = req();
        r.n = 65;
        assert_eq!(r.validate(2, 2, 16, 64), Err(Status::BadN));
        let mut r = req();
        r.select = 7;
        assert_eq!(r.validate(2, 2, 16, 64), Err(Status::BadSelect));
    }

    #[test]
    fn an_action_length_off_the_wire_gives_no_action() {
        let mut r = DecisionResponse::status_only(1, Status::Ok);
        r.action_len = 2;
        assert_eq!(r.action(), Some(&[0.0, 0.0][..]));
        r.action_len = MAX_ACTION as u32 + 1;
        assert_eq!(r.action(), None);
        r.action_len = u32::MAX;
        assert_eq!(r.action(), None);
    }

    /// Every code up to 63 decodes to the status that encodes back to it,
    /// each status from one code only, or else to `Internal`; ten do.
    #[test]
    fn status_codes_round_trip() {
        let mut seen = heapless::Vec::<Status, 64>::new();
        for code in 0..64u32 {
            let s = Status::from_u32(code);
            if s as u32 == code {
                assert!(!seen.contains(&s), "{s:?} from two codes");
                seen.push(s).unwrap();
            } else {
                assert_eq!(s, Status::Internal, "code {code}");
            }
        }
        assert_eq!(seen.len(), 10);
    }
}
