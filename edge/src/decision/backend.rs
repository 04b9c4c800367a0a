//! One trait for every way of computing the proposer and the critic, so that
//! the reranker, parity tests and the service do not care which one runs:
//! host f32 (candle, in the trainer), native f32 and int8 (here), tract f32
//! and int8.

use crate::kernel::f32::PackedParams;
use crate::kernel::int8::{self, QNet};
use crate::kernel::{mlp_forward, Isa, KernelError};
use dpx_shared::manifest::{NetSpec, MAX_ENSEMBLE};

/// Why a backend could not compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendError {
    /// The batch or a width exceeds the backend's compiled capacity.
    Capacity,
    /// The parameter vector does not have the length its spec requires.
    Params,
    /// An int8 weight is -128 or a weight scale is not a positive number:
    /// the kernels' symmetric grid is [-127, 127] (AVX2's VPSIGNB would wrap
    /// -128, so the ISA paths would disagree).
    Int8Range,
    /// The engine behind the backend failed (tract, candle).
    Engine,
}

impl core::fmt::Display for BackendError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Capacity => "batch or width exceeds the backend's capacity",
            Self::Params => "parameter count does not match the network spec",
            Self::Int8Range => {
                "an int8 weight is outside [-127, 127] or a weight scale is not positive"
            }
            Self::Engine => "the inference engine failed",
        })
    }
}

impl core::error::Error for BackendError {}

impl From<KernelError> for BackendError {
    fn from(e: KernelError) -> Self {
        match e {
            KernelError::Capacity => Self::Capacity,
            KernelError::Params => Self::Params,
            KernelError::Int8Range => Self::Int8Range,
        }
    }
}

/// Computes proposer velocities and critic values for a batch of rows.
/// Inputs arrive already normalized; rows are packed without padding.
pub trait Backend {
    /// Velocities for `n` rows of `[obs, goal, x_t, t]`, into `out` (`n * action_dim`).
    fn velocity(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError>;
    /// Per-member critic outputs for `n` rows of `[obs, goal, action]`, into
    /// `out` (`n * ensemble`, member index fastest).
    fn critic(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError>;
}

/// Native f32 backend: borrowed packed weights
/// ([`crate::kernel::f32::pack_into`]), static scratch for up to `N` rows of
/// width up to `W`. Allocates nothing.
pub struct NativeBackend<'w, const N: usize, const W: usize> {
    isa: Isa,
    proposer: &'w NetSpec,
    proposer_params: PackedParams<'w>,
    critic: &'w NetSpec,
    critic_params: [Option<PackedParams<'w>>; MAX_ENSEMBLE],
    members: usize,
    a: [[f32; W]; N],
    b: [[f32; W]; N],
    out: [[f32; 1]; N],
}

impl<'w, const N: usize, const W: usize> NativeBackend<'w, N, W> {
    /// Wraps borrowed specs and parameters; checks lengths and capacity once
    /// so that the hot path does not have to. The matmul runs on `isa`.
    pub fn new(
        isa: Isa,
        proposer: &'w NetSpec,
        proposer_params: PackedParams<'w>,
        critic: &'w NetSpec,
        critic_params: &[PackedParams<'w>],
    ) -> Result<Self, BackendError> {
        let (critic_params, members) =
            Self::checked(proposer, proposer_params, critic, critic_params)?;
        Ok(Self {
            isa,
            proposer,
            proposer_params,
            critic,
            critic_params,
            members,
            a: [[0.0; W]; N],
            b: [[0.0; W]; N],
            out: [[0.0; 1]; N],
        })
    }

    /// [`Self::new`], built in place on the heap: the scratch (`N * W * 8`
    /// bytes) never passes through the stack, which a thread's may not hold.
    #[cfg(feature = "std")]
    pub fn new_boxed(
        isa: Isa,
        proposer: &'w NetSpec,
        proposer_params: PackedParams<'w>,
        critic: &'w NetSpec,
        critic_params: &[PackedParams<'w>],
    ) -> Result<std::boxed::Box<Self>, BackendError> {
        use core::ptr::addr_of_mut;
        let (critic_params, members) =
            Self::checked(proposer, proposer_params, critic, critic_params)?;
        let mut b = std::boxed::Box::<Self>::new_uninit();
        let p = b.as_mut_ptr();
        // SAFETY: every field is written before `assume_init`; the scratch
        // arrays are f32, for which all-zero bytes are 0.0.
        unsafe {
            addr_of_mut!((*p).isa).write(isa);
            addr_of_mut!((*p).proposer).write(proposer);
            addr_of_mut!((*p).proposer_params).write(proposer_params);
            addr_of_mut!((*p).critic).write(critic);
            addr_of_mut!((*p).critic_params).write(critic_params);
            addr_of_mut!((*p).members).write(members);
            addr_of_mut!((*p).a).write_bytes(0, 1);
            addr_of_mut!((*p).b).write_bytes(0, 1);
            addr_of_mut!((*p).out).write_bytes(0, 1);
            Ok(b.assume_init())
        }
    }

    /// Checks lengths and capacity; returns the critic members as stored.
    #[allow(clippy::type_complexity)]
    fn checked(
        proposer: &'w NetSpec,
        proposer_params: PackedParams<'w>,
        critic: &'w NetSpec,
        critic_params: &[PackedParams<'w>],
    ) -> Result<([Option<PackedParams<'w>>; MAX_ENSEMBLE], usize), BackendError> {
        if proposer.max_width() > W || critic.max_width() > W {
            return Err(BackendError::Capacity);
        }
        if critic_params.is_empty() || critic_params.len() > MAX_ENSEMBLE {
            return Err(BackendError::Capacity);
        }
        if proposer_params.as_slice().len() != proposer.param_count()
            || critic_params
                .iter()
                .any(|p| p.as_slice().len() != critic.param_count())
        {
            return Err(BackendError::Params);
        }
        let mut cp = [None; MAX_ENSEMBLE];
        for (d, p) in cp.iter_mut().zip(critic_params) {
            *d = Some(*p);
        }
        Ok((cp, critic_params.len()))
    }
}

impl<const N: usize, const W: usize> Backend for NativeBackend<'_, N, W> {
    fn velocity(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        if n > N {
            return Err(BackendError::Capacity);
        }
        let (a, b) = (self.a.as_flattened_mut(), self.b.as_flattened_mut());
        mlp_forward(
            self.isa,
            self.proposer,
            self.proposer_params,
            inputs,
            n,
            out,
            a,
            b,
        );
        Ok(())
    }

    fn critic(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        if n > N {
            return Err(BackendError::Capacity);
        }
        let m = self.members;
        for (j, params) in self.critic_params[..m].iter().flatten().enumerate() {
            let (a, b) = (self.a.as_flattened_mut(), self.b.as_flattened_mut());
            let q = self.out.as_flattened_mut();
            mlp_forward(self.isa, self.critic, *params, inputs, n, q, a, b);
            for r in 0..n {
                out[r * m + j] = q[r];
            }
        }
        Ok(())
    }
}

/// Native int8 backend: borrowed packed networks, static scratch for up to
/// `N` rows of padded width up to `W`. Allocates nothing.
pub struct NativeInt8Backend<'w, const N: usize, const W: usize> {
    isa: Isa,
    proposer: QNet<'w>,
    critics: [Option<QNet<'w>>; MAX_ENSEMBLE],
    members: usize,
    act: [[u8; W]; N],
    y: [[f32; W]; N],
    out: [f32; N],
}

impl<'w, const N: usize, const W: usize> NativeInt8Backend<'w, N, W> {
    /// Wraps packed networks; checks widths against the capacity once.
    pub fn new(isa: Isa, proposer: QNet<'w>, critics: &[QNet<'w>]) -> Result<Self, BackendError> {
        let (critics, members) = Self::checked(&proposer, critics)?;
        Ok(Self {
            isa,
            proposer,
            critics,
            members,
            act: [[0; W]; N],
            y: [[0.0; W]; N],
            out: [0.0; N],
        })
    }

    /// [`Self::new`], built in place on the heap: the scratch (`N * W * 5`
    /// bytes) never passes through the stack, which a thread's may not hold.
    #[cfg(feature = "std")]
    pub fn new_boxed(
        isa: Isa,
        proposer: QNet<'w>,
        critics: &[QNet<'w>],
    ) -> Result<std::boxed::Box<Self>, BackendError> {
        use core::ptr::addr_of_mut;
        let (critics, members) = Self::checked(&proposer, critics)?;
        let mut b = std::boxed::Box::<Self>::new_uninit();
        let p = b.as_mut_ptr();
        // SAFETY: every field is written before `assume_init`; the scratch
        // arrays are u8 and f32, for which all-zero bytes are 0 and 0.0.
        unsafe {
            addr_of_mut!((*p).isa).write(isa);
            addr_of_mut!((*p).proposer).write(proposer);
            addr_of_mut!((*p).critics).write(critics);
            addr_of_mut!((*p).members).write(members);
            addr_of_mut!((*p).act).write_bytes(0, 1);
            addr_of_mut!((*p).y).write_bytes(0, 1);
            addr_of_mut!((*p).out).write_bytes(0, 1);
            Ok(b.assume_init())
        }
    }

    /// Checks widths and shapes; returns the critics as stored.
    #[allow(clippy::type_complexity)]
    fn checked(
        proposer: &QNet<'w>,
        critics: &[QNet<'w>],
    ) -> Result<([Option<QNet<'w>>; MAX_ENSEMBLE], usize), BackendError> {
        if critics.is_empty() || critics.len() > MAX_ENSEMBLE {
            return Err(BackendError::Capacity);
        }
        if core::iter::once(proposer)
            .chain(critics)
            .any(|net| net.scratch_width() > W)
        {
            return Err(BackendError::Capacity);
        }
        if critics
            .iter()
            .any(|c| c.output() != 1 || c.input() != critics[0].input())
        {
            return Err(BackendError::Params);
        }
        let mut cs = [None; MAX_ENSEMBLE];
        for (d, c) in cs.iter_mut().zip(critics) {
            *d = Some(*c);
        }
        Ok((cs, critics.len()))
    }

    /// The instruction set path the kernels run on.
    pub fn isa(&self) -> Isa {
        self.isa
    }
}

impl<const N: usize, const W: usize> Backend for NativeInt8Backend<'_, N, W> {
    fn velocity(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        if n > N {
            return Err(BackendError::Capacity);
        }
        let (act, y) = (self.act.as_flattened_mut(), self.y.as_flattened_mut());
        Ok(int8::forward(
            self.isa,
            &self.proposer,
            inputs,
            n,
            out,
            act,
            y,
        )?)
    }

    fn critic(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        if n > N {
            return Err(BackendError::Capacity);
        }
        let m = self.members;
        for (j, net) in self.critics[..m].iter().flatten().enumerate() {
            let (act, y) = (self.act.as_flattened_mut(), self.y.as_flattened_mut());
            int8::forward(self.isa, net, inputs, n, &mut self.out, act, y)?;
            for r in 0..n {
                out[r * m + j] = self.out[r];
            }
        }
        Ok(())
    }
}

#[cfg(feature = "std")]
impl<B: Backend + ?Sized> Backend for std::boxed::Box<B> {
    fn velocity(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        (**self).velocity(inputs, n, out)
    }

    fn critic(&mut self, inputs: &[f32], n: usize, out: &mut [f32]) -> Result<(), BackendError> {
        (**self).critic(inputs, n, out)
    }
}
