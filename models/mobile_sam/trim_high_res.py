#!/usr/bin/env python3
"""Removes the high-resolution features from the MobileSAM export made by export_mobilesam.py
(SAM1-family models have none: that export filled them with zeros, 12 MB a frame, so that a
SAM2 loader would accept it): the encoder's `high_res_feats_0/1` outputs and the nodes making
them, the decoder's two inputs of the same names, which no node reads. Needs only `onnx`.

usage: trim_high_res.py ENCODER_IN DECODER_IN ENCODER_OUT DECODER_OUT
"""
import sys

import onnx
import onnx.utils

HIGH_RES = {"high_res_feats_0", "high_res_feats_1"}

encoder_in, decoder_in, encoder_out, decoder_out = sys.argv[1:5]

onnx.utils.extract_model(encoder_in, encoder_out, ["image"], ["image_embed"])

decoder = onnx.load(decoder_in)
read = {name for node in decoder.graph.node for name in node.input}
assert not HIGH_RES & read, "the decoder reads the high-res features: not a SAM1 export"
kept = [i for i in decoder.graph.input if i.name not in HIGH_RES]
del decoder.graph.input[:]
decoder.graph.input.extend(kept)
onnx.checker.check_model(decoder)
onnx.save(decoder, decoder_out)
print("trimmed:", encoder_out, decoder_out)
