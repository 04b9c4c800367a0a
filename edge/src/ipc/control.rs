//! A decision client for control loops: one [`ControlClient::act`] per
//! control period, never longer than the deadline the loop gives it. When
//! the server answers late, refuses, or is gone, the loop gets the last good
//! action again (at first, the fallback it supplied) and a reason; two
//! periods in a row without an answer mark the server dead; the next answer,
//! from the same server or a restarted one, marks it alive again.
//!
//! A connected call allocates nothing of its own; iceoryx2 0.10 allocates
//! one small `Rc` per loaned request (test `alloc.rs`). Reconnecting (at
//! most every [`RETRY`]) allocates once per attempt.

use crate::ipc::{monotonic_ns, Client, RequestError, Wait};
use dpx_shared::manifest::MAX_ACTION;
use dpx_shared::wire::{DecisionRequest, Selection, Status};
use std::string::String;
use std::time::{Duration, Instant};

/// Calls in a row without an answer after which the server counts as dead.
pub const DEAD_AFTER: u32 = 2;

/// How often a disconnected client tries to connect again.
pub const RETRY: Duration = Duration::from_millis(5);

/// Where the action of one call came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// This call's decision.
    Fresh,
    /// This call's decision, finished after the deadline (the server said
    /// [`Status::Late`]; the loop may prefer to hold).
    Late,
    /// The last good action again, and why.
    Held(Hold),
}

/// Why a call held the last action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// No server to ask (not started, or gone and not back yet).
    NotConnected,
    /// No answer before the deadline.
    NoAnswer,
    /// The server answered with this status (a deadline it could not meet,
    /// or a bad request: see docs/wire.md).
    Refused(Status),
}

/// The outcome of one call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation<'a> {
    /// The action to apply.
    pub action: &'a [f32],
    /// Where it came from.
    pub source: Source,
}

/// A control loop's connection to `dpx-edge serve`.
pub struct ControlClient {
    service: String,
    wait: Wait,
    client: Option<Client>,
    last_attempt: Option<Instant>,
    action: [f32; MAX_ACTION],
    action_len: usize,
    seq: u64,
    misses: u32,
    answered: u64,
    fit: bool,
}

/// A fallback action wider than the wire's [`MAX_ACTION`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the fallback action has {0} entries, the wire carries at most {MAX_ACTION}")]
pub struct ActionTooLong(pub usize);

impl ControlClient {
    /// A client of the service `name`, holding `fallback` (the action
    /// dimension) until the first answer. Connects if the server is up;
    /// otherwise [`ControlClient::act`] keeps trying. Sleeps while a request
    /// is out ([`Wait::Block`]).
    pub fn new(name: &str, fallback: &[f32]) -> Result<Self, ActionTooLong> {
        Self::with_wait(name, fallback, Wait::Block)
    }

    /// [`ControlClient::new`], waiting for answers as `wait` says
    /// ([`Wait::Spin`]: the loop's core polls until the answer or the deadline).
    pub fn with_wait(name: &str, fallback: &[f32], wait: Wait) -> Result<Self, ActionTooLong> {
        if fallback.len() > MAX_ACTION {
            return Err(ActionTooLong(fallback.len()));
        }
        let mut action = [0.0; MAX_ACTION];
        action[..fallback.len()].copy_from_slice(fallback);
        let mut c = Self {
            service: name.into(),
            wait,
            client: None,
            last_attempt: None,
            action,
            action_len: fallback.len(),
            seq: 0,
            misses: 0,
            answered: 0,
            fit: false,
        };
        c.reconnect();
        Ok(c)
    }

    /// Asks for the most candidates, up to each call's `n`, whose decision
    /// fits its deadline, instead of `n` exactly ([`FIT_DEADLINE`]): where
    /// `n` does not fit the period, the loop gets fresh decisions of fewer
    /// candidates rather than held actions.
    ///
    /// [`FIT_DEADLINE`]: dpx_shared::wire::FIT_DEADLINE
    pub fn fitting(mut self) -> Self {
        self.fit = true;
        self
    }

    /// One decision for `obs` and `goal` among `n` candidates (0: the
    /// bundle's default) from noise stream `noise_key`, answered within
    /// `deadline` or held.
    pub fn act(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        n: u32,
        noise_key: u64,
        deadline: Duration,
    ) -> Actuation<'_> {
        if self.client.is_none() {
            self.reconnect();
        }
        let source = match self.ask(obs, goal, n, noise_key, deadline) {
            Ok(source) => source,
            Err(hold) => {
                if !matches!(hold, Hold::Refused(_)) {
                    self.misses = self.misses.saturating_add(1);
                }
                Source::Held(hold)
            }
        };
        if matches!(source, Source::Fresh | Source::Late) {
            self.answered += 1;
        }
        Actuation {
            action: &self.action[..self.action_len],
            source,
        }
    }

    fn ask(
        &mut self,
        obs: &[f32],
        goal: &[f32],
        n: u32,
        noise_key: u64,
        deadline: Duration,
    ) -> Result<Source, Hold> {
        let client = self.client.as_mut().ok_or(Hold::NotConnected)?;
        self.seq += 1;
        let mut req = DecisionRequest::new(self.seq, obs, goal, n, Selection::Critic, noise_key)
            .ok_or(Hold::Refused(Status::BadLength))?
            .with_deadline(monotonic_ns() + deadline.as_nanos() as u64);
        if self.fit {
            req = req.fitting();
        }
        let resp = match client.decide(&req, deadline) {
            Ok(r) => r,
            Err(RequestError::Timeout(_)) => return Err(Hold::NoAnswer),
            Err(_) => {
                // The ports are unusable: build them again.
                self.client = None;
                return Err(Hold::NotConnected);
            }
        };
        // Any answer, even a refusal, shows the server alive.
        self.misses = 0;
        let source = match resp.status() {
            Status::Ok => Source::Fresh,
            Status::Late => Source::Late,
            other => return Err(Hold::Refused(other)),
        };
        match resp.action() {
            Some(a) if a.len() == self.action_len && resp.seq == req.seq => {
                self.action[..a.len()].copy_from_slice(a)
            }
            _ => return Err(Hold::Refused(Status::Internal)),
        }
        Ok(source)
    }

    fn reconnect(&mut self) {
        let now = Instant::now();
        if self.last_attempt.is_some_and(|t| now - t < RETRY) {
            return;
        }
        self.last_attempt = Some(now);
        self.client = Client::connect_with(&self.service, Duration::ZERO, self.wait).ok();
    }

    /// False after [`DEAD_AFTER`] calls in a row without an answer.
    pub fn server_alive(&self) -> bool {
        self.client.is_some() && self.misses < DEAD_AFTER
    }

    /// Calls answered with this call's decision ([`Source::Fresh`] or
    /// [`Source::Late`]) so far.
    pub fn answered(&self) -> u64 {
        self.answered
    }
}
