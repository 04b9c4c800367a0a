//! Writes the networks as ONNX (opset 17) with tract's protobuf types, f32 or
//! int8.
//!
//! Biases and LayerNorm affine constants are `[1, N]`, so that they
//! broadcast over the batch in every runtime.
//! GELU and LayerNorm are written out in primitive nodes, the operations of
//! [`dpx_shared::gelu`] and [`dpx_edge::kernel::act`] one for one, rather than as Erf and
//! LayerNormalization, whose approximation and sum order belong to each
//! runtime: with those, the two would drift a few ulps apart and an int8
//! activation would sometimes round the other way; with these, tract and
//! onnxruntime make the native int8 kernel's decisions exactly (the
//! `parity` and `onnxruntime` tests assert it).
//! An int8 linear layer is QuantizeLinear (scale 1, uint8, zero point 128)
//! of its input in quantization units (the first layer multiplies by
//! `1 / s_x`; a hidden layer's LayerNorm has it folded into gamma and beta)
//! -> MatMulInteger (int8 weights) -> Cast -> Mul by `s_x * s_w` -> Add
//! bias: tract and onnxruntime run the matmul on integers, and the graph
//! computes the formulas of [`dpx_edge::kernel::quant`] that the native kernel
//! computes, in tract and onnxruntime alike.

use dpx_edge::kernel::quant::{fold_into_affine, inv_scale, output_scale};
use dpx_shared::gelu::consts::*;
use dpx_shared::manifest::ACT_ZERO_POINT;
use dpx_shared::weights::view::F32s;
use dpx_shared::weights::Int8Layer;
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

    /// `x @ W + b` with int8 weights and the input quantized: `x * (1 / s_x)`
    /// for the first layer, `x` itself for hidden ones (their LayerNorm has
    /// `1 / s_x` folded in), then QuantizeLinear with scale 1. QuantizeLinear
    /// at scale `s_x` divides in onnxruntime and multiplies by the
    /// reciprocal in tract, which differ in the last bit now and then.
    #[allow(clippy::too_many_arguments)]
    fn linear_int8(
        &mut self,
        x: &str,
        q: &Int8Layer,
        act_scale: f32,
        first: bool,
        b: &[f32],
        (i, o): (usize, usize),
        name: &str,
    ) -> String {
        let one = self.scalar("one", 1.0);
        let zp = self.raw_constant(
            &format!("{name}_act_zero_point"),
            &[],
            DataType::Uint8,
            vec![ACT_ZERO_POINT],
        );
        let xs = if first {
            let inv = self.scalar(&format!("{name}_act_inv_scale"), inv_scale(act_scale));
            self.node("Mul", &[x, &inv], vec![])
        } else {
            x.to_string()
        };
        let xq = self.node("QuantizeLinear", &[&xs, &one, &zp], vec![]);
        let raw = q.weight.iter().map(|&v| v as u8).collect();
        let w = self.raw_constant(&format!("{name}_weight_int8"), &[i, o], DataType::Int8, raw);
        let acc = self.node("MatMulInteger", &[&xq, &w, &zp], vec![]);
        let accf = self.cast(&acc, DataType::Float);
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
            let (i, o) = (l.input, l.output);
            let (w, b) = (&params[l.weights()], &params[l.bias()]);
            let name = format!("{prefix}_l{k}");
            x = match int8 {
                None => self.linear_f32(&x, w, b, (i, o), &name),
                Some(q) => {
                    let (layer, scale) = (&q.layers[k], q.act_scales[k]);
                    self.linear_int8(&x, layer, scale, k == 0, b, (i, o), &name)
                }
            };
            if l.hidden {
                x = self.gelu(&x);
                let mut gamma = params[l.gamma()].to_vec();
                let mut beta = params[l.beta()].to_vec();
                if let Some(q) = int8 {
                    let inv = inv_scale(q.act_scales[k + 1]);
                    let smooth = F32s::Values(&q.layers[k + 1].smooth);
                    fold_into_affine(&mut gamma, &mut beta, smooth, inv);
                }
                let g = self.constant(&format!("{name}_ln_scale"), &[1, o], &gamma);
                let bt = self.constant(&format!("{name}_ln_bias"), &[1, o], &beta);
                x = self.layer_norm(&x, o, &g, &bt, spec.layer_norm_eps);
            }
        }
        x
    }

    fn scalar(&mut self, hint: &str, v: f32) -> String {
        self.constant(hint, &[], &[v])
    }

    /// [`dpx_shared::gelu::gelu`], one node per operation: `(x * 0.5) * (erf(x) + 1)`.
    fn gelu(&mut self, x: &str) -> String {
        let e = self.erf(x);
        let one = self.scalar("one", 1.0);
        let half = self.scalar("half", 0.5);
        let a = self.node("Add", &[&e, &one], vec![]);
        let h = self.node("Mul", &[x, &half], vec![]);
        self.node("Mul", &[&h, &a], vec![])
    }

    /// [`dpx_shared::gelu::erf`] of `x / sqrt 2`: clamp, two Horner chains,
    /// a reciprocal (not Div, which tract turns into one and onnxruntime
    /// does not).
    fn erf(&mut self, x: &str) -> String {
        let scale = self.scalar("erf_scale", ERF_SCALE);
        let lo = self.scalar("erf_lo", -ERF_CLAMP);
        let hi = self.scalar("erf_hi", ERF_CLAMP);
        let xs = self.node("Mul", &[x, &scale], vec![]);
        let xc = self.node("Clip", &[&xs, &lo, &hi], vec![]);
        let x2 = self.node("Mul", &[&xc, &xc], vec![]);
        let p = self.horner(&ERF_P, &x2);
        let q = self.horner(&ERF_Q, &x2);
        let num = self.node("Mul", &[&xc, &p], vec![]);
        let r = self.node("Reciprocal", &[&q], vec![]);
        self.node("Mul", &[&num, &r], vec![])
    }

    fn horner(&mut self, c: &[f32], x: &str) -> String {
        let mut acc = self.scalar("poly", c[0]);
        for &k in &c[1..] {
            let m = self.node("Mul", &[&acc, x], vec![]);
            let k = self.scalar("poly", k);
            acc = self.node("Add", &[&m, &k], vec![]);
        }
        acc
    }

    /// `sum(x) along the last axis` in f64, rounded to f32, `[batch, 1]`.
    fn sum_f64(&mut self, x64: &str) -> String {
        let axes = self.raw_constant("axes", &[1], DataType::Int64, (-1i64).to_le_bytes().into());
        let s = self.node("ReduceSum", &[x64, &axes], vec![attr_int("keepdims", 1)]);
        self.cast(&s, DataType::Float)
    }

    fn cast(&mut self, x: &str, to: DataType) -> String {
        self.node("Cast", &[x], vec![attr_int("to", to as i64)])
    }

    /// [`dpx_edge::kernel::act::gelu_stats`] and [`dpx_edge::kernel::act::normalize`],
    /// one node per operation, over rows of width `w`, instead of one
    /// LayerNormalization node whose sum order is the runtime's.
    fn layer_norm(&mut self, x: &str, w: usize, gamma: &str, beta: &str, eps: f32) -> String {
        let inv_w = self.scalar("inv_width", 1.0 / w as f32);
        let x64 = self.cast(x, DataType::Double);
        let s = self.sum_f64(&x64);
        let mean = self.node("Mul", &[&s, &inv_w], vec![]);
        let d = self.node("Sub", &[x, &mean], vec![]);
        let d64 = self.cast(&d, DataType::Double);
        let sq = self.node("Mul", &[&d64, &d64], vec![]);
        let s = self.sum_f64(&sq);
        let var = self.node("Mul", &[&s, &inv_w], vec![]);
        let eps = self.scalar("eps", eps);
        let ve = self.node("Add", &[&var, &eps], vec![]);
        let sd = self.node("Sqrt", &[&ve], vec![]);
        let inv = self.node("Reciprocal", &[&sd], vec![]);
        let n = self.node("Mul", &[&d, &inv], vec![]);
        let g = self.node("Mul", &[&n, gamma], vec![]);
        self.node("Add", &[&g, beta], vec![])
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
