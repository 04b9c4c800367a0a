//! Every edge backend of a bundle, by the name parity reports and benches
//! use; the tract ones are built with the `tract` feature.

#[cfg(feature = "tract")]
use crate::bundle::tract_backend::{Precision, TractBackend};
use crate::bundle::{Bundle, BundleError, MAX_WIDTH};
use crate::decision::backend::Backend;
use crate::kernel::Isa;
use dpx_shared::wire::MAX_N;
use std::boxed::Box;

/// An edge backend, named as reports and `--backend` name it ([`Self::name`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EdgeBackend {
    /// Native f32 kernels, static buffers (no heap per decision).
    NativeF32,
    /// Native int8 kernels, static buffers (needs an int8 bundle).
    NativeInt8,
    /// tract running the f32 ONNX graphs.
    TractF32,
    /// tract running the int8 ONNX graphs.
    TractInt8,
}

impl EdgeBackend {
    /// Every edge backend.
    pub const ALL: [Self; 4] = [
        Self::NativeF32,
        Self::NativeInt8,
        Self::TractF32,
        Self::TractInt8,
    ];

    /// The name reports use: `native-f32`, `native-int8`, `tract-f32`, `tract-int8`.
    pub const fn name(self) -> &'static str {
        match self {
            Self::NativeF32 => "native-f32",
            Self::NativeInt8 => "native-int8",
            Self::TractF32 => "tract-f32",
            Self::TractInt8 => "tract-int8",
        }
    }

    /// Whether it needs the bundle's int8 models.
    pub const fn is_int8(self) -> bool {
        matches!(self, Self::NativeInt8 | Self::TractInt8)
    }

    /// Whether this build can run it (the tract ones need the `tract` feature).
    pub const fn is_built(self) -> bool {
        match self {
            Self::NativeF32 | Self::NativeInt8 => true,
            Self::TractF32 | Self::TractInt8 => cfg!(feature = "tract"),
        }
    }

    /// Builds it on `bundle` for up to [`MAX_N`] candidates; the native
    /// kernels run on `isa`.
    pub fn build<'b>(
        self,
        bundle: &'b Bundle,
        isa: Isa,
    ) -> Result<Box<dyn Backend + Send + 'b>, BundleError> {
        Ok(match self {
            Self::NativeF32 => bundle
                .native_backend::<MAX_N, MAX_WIDTH>(isa)
                .map_err(BundleError::Backend)?,
            Self::NativeInt8 => bundle.native_int8_backend::<MAX_N, MAX_WIDTH>(isa)?,
            #[cfg(feature = "tract")]
            Self::TractF32 => Box::new(TractBackend::new(bundle, Precision::F32)?),
            #[cfg(feature = "tract")]
            Self::TractInt8 => Box::new(TractBackend::new(bundle, Precision::Int8)?),
            #[cfg(not(feature = "tract"))]
            Self::TractF32 | Self::TractInt8 => {
                return Err(BundleError::NotBuilt {
                    backend: self.name(),
                    feature: "tract",
                })
            }
        })
    }
}

/// A boxed backend borrowing its bundle.
type BoxedBackend<'b> = Box<dyn Backend + Send + 'b>;

self_cell::self_cell!(
    /// A loaded bundle and one backend built on it, as one owned value, so
    /// that a server can hold it and swap it for another.
    pub struct LoadedBackend {
        owner: Bundle,
        #[not_covariant]
        dependent: BoxedBackend,
    }
);

impl LoadedBackend {
    /// Loads (and verifies) the bundle in `dir` and builds `which` on it.
    pub fn load(dir: &std::path::Path, which: EdgeBackend, isa: Isa) -> Result<Self, BundleError> {
        Self::try_new(Bundle::load(dir)?, |b| which.build(b, isa))
    }

    /// The bundle.
    pub fn bundle(&self) -> &Bundle {
        self.borrow_owner()
    }
}

impl Backend for LoadedBackend {
    fn velocity(
        &mut self,
        inputs: &[f32],
        n: usize,
        out: &mut [f32],
    ) -> Result<(), crate::BackendError> {
        self.with_dependent_mut(|_, b| b.velocity(inputs, n, out))
    }

    fn critic(
        &mut self,
        inputs: &[f32],
        n: usize,
        out: &mut [f32],
    ) -> Result<(), crate::BackendError> {
        self.with_dependent_mut(|_, b| b.critic(inputs, n, out))
    }
}
