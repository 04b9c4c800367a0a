#!/usr/bin/env python3
"""Runs one ONNX graph of a bundle in onnxruntime on a batch of rows.

Reads ROWS rows of little-endian f32 from INPUT (the graph's input width
each), runs the graph (CPU, one thread) and writes its one output as
little-endian f32 to OUTPUT. The cross-crate test compares that with the
native kernels.
"""
import argparse

import numpy as np
import onnxruntime as ort


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("model")
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--rows", type=int, required=True)
    args = p.parse_args()
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    # Without VNNI, onnxruntime multiplies u8 x s8 with VPMADDUBSW, whose i16
    # pair sums saturate; this option has it use u8 x u8 where weights leave
    # [-64, 63], so the int8 graphs compute the exact integers there too.
    opts.add_session_config_entry("session.x64quantprecision", "1")
    s = ort.InferenceSession(args.model, opts, providers=["CPUExecutionProvider"])
    (inp,) = s.get_inputs()
    x = np.fromfile(args.input, dtype="<f4").reshape(args.rows, inp.shape[1])
    (y,) = s.run(None, {inp.name: x})
    y.astype("<f4").tofile(args.output)


if __name__ == "__main__":
    main()
