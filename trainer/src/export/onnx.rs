//! Writes the networks as ONNX (opset 17) with tract's protobuf types.
//!
//! Shapes follow what tract optimizes well (DESIGN.md section 2): biases and
//! LayerNorm affine constants as `[1, N]`, LayerNormalization as one op, and
//! GELU in the erf form `0.5 * x * (1 + erf(x / sqrt 2))` that tract fuses.

use dpx_shared::NetSpec;
use prost::Message;
use tract_onnx::pb::{
    attribute_proto::AttributeType,
    tensor_proto::DataType,
    tensor_shape_proto::{dimension, Dimension},
    type_proto, AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto, TensorProto,
    TensorShapeProto, TypeProto, ValueInfoProto,
};

/// Opset the exported graphs use.
pub const OPSET: i64 = 17;

/// Builds a graph node by node, naming intermediate values uniquely.
struct Builder {
    graph: GraphProto,
    counter: usize,
}

impl Builder {
    fn new(name: &str) -> Self {
        Self {
            graph: GraphProto {
                name: name.into(),
                ..Default::default()
            },
            counter: 0,
        }
    }

    fn fresh(&mut self, hint: &str) -> String {
        self.counter += 1;
        format!("{hint}_{}", self.counter)
    }

    fn constant(&mut self, hint: &str, dims: &[usize], values: &[f32]) -> String {
        let name = self.fresh(hint);
        let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.graph.initializer.push(TensorProto {
            name: name.clone(),
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: DataType::Float as i32,
            raw_data: raw,
            ..Default::default()
        });
        name
    }

    fn node(&mut self, op: &str, inputs: &[&str], attrs: Vec<AttributeProto>) -> String {
        let out = self.fresh(&op.to_lowercase());
        self.graph.node.push(NodeProto {
            op_type: op.into(),
            name: out.clone(),
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![out.clone()],
            attribute: attrs,
            ..Default::default()
        });
        out
    }

    /// One MLP on `x`, returning its output value name.
    fn mlp(&mut self, spec: &NetSpec, params: &[f32], x: &str, prefix: &str) -> String {
        let mut x = x.to_string();
        for (k, l) in spec.layers().enumerate() {
            let (i, o, off) = (l.input, l.output, l.offset);
            let w = self.constant(
                &format!("{prefix}_l{k}_weight"),
                &[i, o],
                &params[off..off + i * o],
            );
            let b = self.constant(
                &format!("{prefix}_l{k}_bias"),
                &[1, o],
                &params[off + i * o..off + i * o + o],
            );
            let mm = self.node("MatMul", &[&x, &w], vec![]);
            x = self.node("Add", &[&mm, &b], vec![]);
            if l.hidden {
                x = self.gelu(&x);
                let g = self.constant(
                    &format!("{prefix}_l{k}_ln_scale"),
                    &[1, o],
                    &params[off + i * o + o..off + i * o + 2 * o],
                );
                let bt = self.constant(
                    &format!("{prefix}_l{k}_ln_bias"),
                    &[1, o],
                    &params[off + i * o + 2 * o..off + i * o + 3 * o],
                );
                let attrs = vec![
                    attr_int("axis", -1),
                    attr_float("epsilon", spec.layer_norm_eps),
                ];
                x = self.node("LayerNormalization", &[&x, &g, &bt], attrs);
            }
        }
        x
    }

    fn gelu(&mut self, x: &str) -> String {
        let sqrt2 = self.constant("sqrt2", &[], &[std::f32::consts::SQRT_2]);
        let one = self.constant("one", &[], &[1.0]);
        let half = self.constant("half", &[], &[0.5]);
        let d = self.node("Div", &[x, &sqrt2], vec![]);
        let e = self.node("Erf", &[&d], vec![]);
        let a = self.node("Add", &[&e, &one], vec![]);
        let m = self.node("Mul", &[x, &a], vec![]);
        self.node("Mul", &[&m, &half], vec![])
    }

    fn finish(mut self, input: (&str, usize), output: (&str, &str, usize)) -> Vec<u8> {
        self.graph.input.push(value_info(input.0, input.1));
        // Rename the last value to the public output name with an Identity.
        self.graph.node.push(NodeProto {
            op_type: "Identity".into(),
            name: output.0.into(),
            input: vec![output.1.into()],
            output: vec![output.0.into()],
            ..Default::default()
        });
        self.graph.output.push(value_info(output.0, output.2));
        let model = ModelProto {
            ir_version: 8,
            producer_name: "dpx".into(),
            producer_version: env!("CARGO_PKG_VERSION").into(),
            opset_import: vec![OperatorSetIdProto {
                domain: String::new(),
                version: OPSET,
            }],
            graph: Some(self.graph),
            ..Default::default()
        };
        model.encode_to_vec()
    }
}

fn attr_int(name: &str, v: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Int as i32,
        i: v,
        ..Default::default()
    }
}

fn attr_float(name: &str, v: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Float as i32,
        f: v,
        ..Default::default()
    }
}

/// `[batch, width]` f32 with a symbolic batch dimension.
fn value_info(name: &str, width: usize) -> ValueInfoProto {
    let dims = vec![
        Dimension {
            value: Some(dimension::Value::DimParam("batch".into())),
            ..Default::default()
        },
        Dimension {
            value: Some(dimension::Value::DimValue(width as i64)),
            ..Default::default()
        },
    ];
    let tensor = type_proto::Tensor {
        elem_type: DataType::Float as i32,
        shape: Some(TensorShapeProto { dim: dims }),
    };
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto {
            value: Some(type_proto::Value::TensorType(tensor)),
            ..Default::default()
        }),
        ..Default::default()
    }
}

/// The proposer velocity field: input `x` `[batch, obs + goal + action + 1]`,
/// output `velocity` `[batch, action]`.
pub fn proposer(spec: &NetSpec, params: &[f32]) -> Vec<u8> {
    let mut b = Builder::new("dpx_proposer");
    let y = b.mlp(spec, params, "x", "proposer");
    b.finish(
        ("x", spec.input as usize),
        ("velocity", &y, spec.output as usize),
    )
}

/// The critic ensemble: input `x` `[batch, obs + goal + action]`, output `q`
/// `[batch, members]` (one column per member).
pub fn critic(spec: &NetSpec, members: &[&[f32]]) -> Vec<u8> {
    let mut b = Builder::new("dpx_critic");
    let outs: Vec<String> = members
        .iter()
        .enumerate()
        .map(|(j, p)| b.mlp(spec, p, "x", &format!("critic{j}")))
        .collect();
    let refs: Vec<&str> = outs.iter().map(|s| s.as_str()).collect();
    let q = b.node("Concat", &refs, vec![attr_int("axis", 1)]);
    b.finish(("x", spec.input as usize), ("q", &q, members.len()))
}
