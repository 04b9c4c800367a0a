//! What a served bundle takes, told to clients as attributes of the
//! `dpx/NAME/decide` service (docs/wire.md, "What the server serves"): a
//! client learns the observation, goal and action widths and the default
//! N before its first request, from iceoryx2 alone. The server defines them
//! when it creates the service and requires them when it opens one that
//! clients kept alive, so they never describe another bundle.

use dpx_shared::wire::{MAX_N, WIRE_VERSION};
use dpx_shared::Manifest;
use iceoryx2::service::attribute::{AttributeSet, AttributeVerifier};
use std::string::{String, ToString};

/// The attribute keys, in the order of [`ServiceInfo`]'s fields.
pub const KEYS: [&str; 7] = [
    "dpx.wire_version",
    "dpx.obs_dim",
    "dpx.goal_dim",
    "dpx.action_dim",
    "dpx.default_n",
    "dpx.max_n",
    "dpx.env",
];

/// What the server of a service takes and answers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceInfo {
    /// The wire version requests must carry.
    pub wire_version: u32,
    /// `obs_len` every request must have.
    pub obs_dim: u32,
    /// `goal_len` every request must have.
    pub goal_dim: u32,
    /// `action_len` of every answered action.
    pub action_dim: u32,
    /// Candidates of a request with `n = 0`.
    pub default_n: u32,
    /// The largest `n` a request may ask for.
    pub max_n: u32,
    /// The environment the bundle was trained for.
    pub env: String,
}

/// Why a service's attributes do not describe a dpx server.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("the service's attribute '{0}' is missing or not what a dpx server writes")]
pub struct BadAttribute(pub &'static str);

impl ServiceInfo {
    /// What a server of `m` tells its clients.
    pub fn of(m: &Manifest) -> Self {
        Self {
            wire_version: WIRE_VERSION,
            obs_dim: m.obs_dim,
            goal_dim: m.goal_dim,
            action_dim: m.action_dim,
            default_n: m.default_n,
            max_n: MAX_N as u32,
            env: m.env.as_str().to_string(),
        }
    }

    fn values(&self) -> [String; 7] {
        [
            self.wire_version.to_string(),
            self.obs_dim.to_string(),
            self.goal_dim.to_string(),
            self.action_dim.to_string(),
            self.default_n.to_string(),
            self.max_n.to_string(),
            self.env.clone(),
        ]
    }

    /// The attributes as a requirement: defined when the service is created,
    /// checked when it exists.
    pub fn verifier(&self) -> Result<AttributeVerifier, BadAttribute> {
        let mut v = AttributeVerifier::new();
        for (key, value) in KEYS.iter().zip(self.values()) {
            let bad = || BadAttribute(key);
            let k = (*key).try_into().map_err(|_| bad())?;
            let val = value.as_str().try_into().map_err(|_| bad())?;
            v = v.require(&k, &val).map_err(|_| bad())?;
        }
        Ok(v)
    }

    /// Reads them back from a service's attributes.
    pub fn from_attributes(a: &AttributeSet) -> Result<Self, BadAttribute> {
        let text = |key: &'static str| -> Result<String, BadAttribute> {
            let k = key.try_into().map_err(|_| BadAttribute(key))?;
            let v = a.key_value(&k, 0).ok_or(BadAttribute(key))?;
            Ok(v.to_string())
        };
        let number = |key: &'static str| -> Result<u32, BadAttribute> {
            text(key)?.parse().map_err(|_| BadAttribute(key))
        };
        Ok(Self {
            wire_version: number(KEYS[0])?,
            obs_dim: number(KEYS[1])?,
            goal_dim: number(KEYS[2])?,
            action_dim: number(KEYS[3])?,
            default_n: number(KEYS[4])?,
            max_n: number(KEYS[5])?,
            env: text(KEYS[6])?,
        })
    }
}
