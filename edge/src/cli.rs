//! The edge's types as command-line values, for `dpx-edge` and `dpx`: the
//! library types stay free of clap, and both binaries parse and list the
//! same names.

use crate::bundle::EdgeBackend;
use crate::ipc::Wait;
use crate::MemberCombine;
use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};

/// `--backend NAME`: `native-f32` (alias `native`), `native-int8`,
/// `tract-f32` (alias `tract`), `tract-int8`.
pub fn backend() -> impl TypedValueParser<Value = EdgeBackend> {
    let values = EdgeBackend::ALL.map(|b| {
        let v = PossibleValue::new(b.name());
        match b {
            EdgeBackend::NativeF32 => v
                .alias("native")
                .help("native f32 kernels, static buffers (no heap per decision)"),
            EdgeBackend::NativeInt8 => {
                v.help("native int8 kernels, static buffers (needs an int8 bundle)")
            }
            EdgeBackend::TractF32 => v.alias("tract").help("tract running the f32 ONNX graphs"),
            EdgeBackend::TractInt8 => v.help("tract running the int8 ONNX graphs"),
        }
    });
    by_name(values, EdgeBackend::from_name)
}

/// `--wait block|spin`.
pub fn wait() -> impl TypedValueParser<Value = Wait> {
    let values = Wait::ALL.map(|w| {
        PossibleValue::new(w.name()).help(match w {
            Wait::Block => "sleep on an event until the other side notifies",
            Wait::Spin => "poll the shared memory, one core busy",
        })
    });
    by_name(values, Wait::from_name)
}

/// `--members min|mean`.
pub fn member_combine() -> impl TypedValueParser<Value = MemberCombine> {
    let values = MemberCombine::ALL.map(|c| {
        PossibleValue::new(c.name()).help(match c {
            MemberCombine::Min => "the worst critic member's value (pessimistic)",
            MemberCombine::Mean => "the critic members' mean value",
        })
    });
    by_name(values, MemberCombine::from_name)
}

/// A parser that admits the names of `values` and maps each through
/// `from_name`, which must know every one of them.
fn by_name<T: Clone + Send + Sync + 'static>(
    values: impl IntoIterator<Item = PossibleValue>,
    from_name: fn(&str) -> Option<T>,
) -> impl TypedValueParser<Value = T> {
    PossibleValuesParser::new(values)
        .map(move |name| from_name(&name).expect("clap admits only listed names"))
}
