//! Writes the networks as ONNX (opset 17) with tract's protobuf types, f32 or
//! int8.
//!
//! Shapes follow what tract optimizes well (DESIGN.md section 2): biases and
//! LayerNorm affine constants as `[1, N]`, LayerNormalization as one op, and
//! GELU in the erf form `0.5 * x * (1 + erf(x / sqrt 2))` that tract fuses.
//! An int8 linear layer is QuantizeLinear (uint8, zero point 128) ->
//! MatMulInteger (int8 weights) -> Cast -> Mul by `s_x * s_w` -> Add bias:
//! tract and onnxruntime run the matmul on integers, and the graph computes
//! the formulas of [`crate::quant`] that the native kernel computes.

use crate::quant::output_scale;
use dpx_shared::manifest::ACT_ZERO_POINT;
use dpx_shared::weights::Int8Layer;
use dpx_shared::NetSpec;
use prost::Message;
use std::string::{String, ToString};
use std::vec::Vec;
use std::{format, vec};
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
        let raw = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.raw_constant(hint, dims, DataType::Float, raw)
    }

    fn raw_constant(&mut self, hint: &str, dims: &[usize], dt: DataType, raw: Vec<u8>) -> String {
        let name = self.fresh(hint);
        self.graph.initializer.push(TensorProto {
            name: name.clone(),
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: dt as i32,
            raw_data: raw,
            ..Default::default()
        });
        name
    }

    /// `x @ W + b` in f32.
    fn linear_f32(
        &mut self,
        x: &str,
        w: &[f32],
        b: &[f32],
        (i, o): (usize, usize),
        name: &str,
    ) -> String {
        let w = self.constant(&format!("{name}_weight"), &[i, o], w);
        let b = self.constant(&format!("{name}_bias"), &[1, o], b);
        let mm = self.node("MatMul", &[x, &w], vec![]);
        self.node("Add", &[&mm, &b], vec![])
    }

    /// `x @ W + b` with the input quantized at `act_scale` and int8 weights.
    fn linear_int8(
        &mut self,
        x: &str,
        q: &Int8Layer,
        act_scale: f32,
        b: &[f32],
        (i, o): (usize, usize),
        name: &str,
    ) -> String {
        let sx = self.constant(&format!("{name}_act_scale"), &[], &[act_scale]);
        let zp = self.raw_constant(
            &format!("{name}_act_zero_point"),
            &[],
            DataType::Uint8,
            vec![ACT_ZERO_POINT],
        );
        let xq = self.node("QuantizeLinear", &[x, &sx, &zp], vec![]);
        let raw = q.weight.iter().map(|&v| v as u8).collect();
        let w = self.raw_constant(&format!("{name}_weight_int8"), &[i, o], DataType::Int8, raw);
        let acc = self.node("MatMulInteger", &[&xq, &w, &zp], vec![]);
        let accf = self.node(
            "Cast",
            &[&acc],
            vec![attr_int("to", DataType::Float as i64)],
        );
        let scale: Vec<f32> = q
            .scale
            .iter()
            .map(|&sw| output_scale(act_scale, sw))
            .collect();
        let s = self.constant(&format!("{name}_out_scale"), &[1, o], &scale);
        let y = self.node("Mul", &[&accf, &s], vec![]);
        let b = self.constant(&format!("{name}_bias"), &[1, o], b);
        self.node("Add", &[&y, &b], vec![])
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
    fn mlp(
        &mut self,
        spec: &NetSpec,
        params: &[f32],
        int8: Option<Int8Net>,
        x: &str,
        prefix: &str,
    ) -> String {
        let mut x = x.to_string();
        for (k, l) in spec.layers().enumerate() {
            let (i, o, off) = (l.input, l.output, l.offset);
            let (w, b) = (
                &params[off..off + i * o],
                &params[off + i * o..off + i * o + o],
            );
            let name = format!("{prefix}_l{k}");
            x = match int8 {
                None => self.linear_f32(&x, w, b, (i, o), &name),
                Some(q) => self.linear_int8(&x, &q.layers[k], q.act_scales[k], b, (i, o), &name),
            };
            if l.hidden {
                x = self.gelu(&x);
                let g = self.constant(
                    &format!("{name}_ln_scale"),
                    &[1, o],
                    &params[off + i * o + o..off + i * o + 2 * o],
                );
                let bt = self.constant(
                    &format!("{name}_ln_bias"),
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

/// The int8 form of one network: its quantized layers and the activation
/// scale of each layer's input.
#[derive(Debug, Clone, Copy)]
pub struct Int8Net<'a> {
    /// Layers, first to last.
    pub layers: &'a [Int8Layer],
    /// Input activation scale per layer.
    pub act_scales: &'a [f32],
}

/// The proposer velocity field: input `x` `[batch, obs + goal + action + 1]`,
/// output `velocity` `[batch, action]`; int8 when `int8` is given.
pub fn proposer(spec: &NetSpec, params: &[f32], int8: Option<Int8Net>) -> Vec<u8> {
    let mut b = Builder::new("dpx_proposer");
    let y = b.mlp(spec, params, int8, "x", "proposer");
    b.finish(
        ("x", spec.input as usize),
        ("velocity", &y, spec.output as usize),
    )
}

/// The critic ensemble: input `x` `[batch, obs + goal + action]`, output `q`
/// `[batch, members]` (one column per member); int8 when `int8` has one
/// entry per member.
pub fn critic(spec: &NetSpec, members: &[&[f32]], int8: Option<&[Int8Net]>) -> Vec<u8> {
    let mut b = Builder::new("dpx_critic");
    let outs: Vec<String> = members
        .iter()
        .enumerate()
        .map(|(j, p)| b.mlp(spec, p, int8.map(|q| q[j]), "x", &format!("critic{j}")))
        .collect();
    let refs: Vec<&str> = outs.iter().map(|s| s.as_str()).collect();
    let q = b.node("Concat", &refs, vec![attr_int("axis", 1)]);
    b.finish(("x", spec.input as usize), ("q", &q, members.len()))
}
