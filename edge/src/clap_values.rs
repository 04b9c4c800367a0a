//! The edge's types as command-line values (`clap::ValueEnum`), for
//! `dpx-edge` and `dpx`: both parse and list the same names, with the same
//! help, and the library types need clap only where a program asks for it.

use crate::bundle::EdgeBackend;
use crate::kernel::IsaKind;
use crate::MemberCombine;
use clap::builder::PossibleValue;
use clap::ValueEnum;

impl ValueEnum for EdgeBackend {
    fn value_variants<'a>() -> &'a [Self] {
        &Self::ALL
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            Self::NativeF32 => v
                .alias("native")
                .help("native f32 kernels, static buffers (no heap per decision)"),
            Self::NativeInt8 => {
                v.help("native int8 kernels, static buffers (needs an int8 bundle)")
            }
            Self::TractF32 => v.alias("tract").help("tract running the f32 ONNX graphs"),
            Self::TractInt8 => v.help("tract running the int8 ONNX graphs"),
        })
    }
}

impl ValueEnum for MemberCombine {
    fn value_variants<'a>() -> &'a [Self] {
        &Self::ALL
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            Self::Min => v.help("the worst critic member's value (pessimistic)"),
            Self::Mean => v.help("the critic members' mean value"),
        })
    }
}

impl ValueEnum for IsaKind {
    fn value_variants<'a>() -> &'a [Self] {
        &Self::ALL
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            Self::Portable => v.help("plain Rust, any CPU (the reference)"),
            Self::Avx2 => v.help("AVX2 and FMA (x86_64)"),
            Self::AvxVnni => v.help("AVX-VNNI for int8 matmuls, AVX2 for f32 (x86_64)"),
            Self::Avx512Vnni => v.help("AVX-512 with VNNI (x86_64)"),
            Self::Amx => v.help("AMX tiles for int8 matmuls (x86_64, Linux)"),
            Self::Neon => v.help("NEON FMA for f32 matmuls (aarch64)"),
            Self::Dotprod => v.help("SDOT for int8 matmuls, NEON for f32 (aarch64)"),
            Self::I8mm => v.help("SMMLA for int8 matmuls, NEON for f32 (aarch64)"),
        })
    }
}

#[cfg(feature = "ipc")]
impl ValueEnum for crate::ipc::Wait {
    fn value_variants<'a>() -> &'a [Self] {
        &Self::ALL
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let v = PossibleValue::new(self.name());
        Some(match self {
            Self::Block => v.help("sleep on an event until the other side notifies"),
            Self::Spin => v.help("poll the shared memory, one core busy"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_and_alias_parses_to_its_value() {
        for b in EdgeBackend::ALL {
            assert_eq!(EdgeBackend::from_str(b.name(), false), Ok(b));
        }
        assert_eq!(
            EdgeBackend::from_str("native", false),
            Ok(EdgeBackend::NativeF32)
        );
        assert_eq!(
            EdgeBackend::from_str("tract", false),
            Ok(EdgeBackend::TractF32)
        );
        assert!(EdgeBackend::from_str("onnxruntime", false).is_err());
        assert_eq!(
            MemberCombine::from_str("mean", false),
            Ok(MemberCombine::Mean)
        );
        for kind in IsaKind::ALL {
            assert_eq!(IsaKind::from_str(kind.name(), false), Ok(kind));
        }
    }
}
