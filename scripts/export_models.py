"""Exports the neural localiser's models to ONNX with the I/O the Rust side expects
(perception_sidecar/src/models/{features,sam2}.rs), on a machine where the weights exist.

    python3 -m venv target/export-venv && target/export-venv/bin/pip install torch onnx onnxruntime
    # DINOv2 (Hugging Face transformers) and/or SAM2.1 (github.com/facebookresearch/sam2):
    target/export-venv/bin/pip install transformers 'git+https://github.com/facebookresearch/sam2'
    target/export-venv/bin/python scripts/export_models.py --out models \\
        --encoder dinov2 --dinov2 facebook/dinov2-with-registers-large \\
        --sam2-checkpoint checkpoints/sam2.1_hiera_large.pt --sam2-config configs/sam2.1/sam2.1_hiera_l.yaml

Writes, for config/align_neural.toml:
- the encoder (`dinov2_vitl14_reg.onnx` or `pe_spatial.onnx`): `pixel_values` [1, 3, H, W] (H, W multiples of the patch) → `last_hidden_state`
  [1, T + N, D], T leading tokens (CLS, registers) then the N patch tokens row by row. The
  script prints T, the value of `skip_tokens`.
- `sam2.1_hiera_large.encoder.onnx`: `image` [1, 3, 1024, 1024] (ImageNet-normalised) →
  `image_embed` [1, 256, 64, 64], `high_res_feats_0` [1, 32, 256, 256], `high_res_feats_1`
  [1, 64, 128, 128], as SAM2ImagePredictor.set_image computes them.
- `sam2.1_hiera_large.decoder.onnx`: those three, `point_coords` [1, P, 2] (the 1024 frame),
  `point_labels` [1, P] (float; 1 object, 0 background, −1 padding), `mask_input`
  [1, 1, 256, 256], `has_mask_input` [1] → `masks` [1, 3, 256, 256] low-resolution logits,
  `iou_predictions` [1, 3]. The prompt is not padded inside: keep `pad_prompt = true`.

Every export is checked against PyTorch on a random input with ONNX Runtime. PE-spatial
(github.com/facebookresearch/perception_models) goes through the same encoder wrapper with
`--encoder pe --pe-config PE-Spatial-G14-448`; its 2-D RoPE may need a newer opset.
Nothing here ran in the repository's CI: there are no weights there."""

import argparse
from pathlib import Path

import numpy as np
import torch
from torch import nn


class TokenEncoder(nn.Module):
    """Patch tokens as `last_hidden_state`, whatever the backbone calls them."""

    def __init__(self, backbone, kind):
        super().__init__()
        self.backbone, self.kind = backbone, kind

    def forward(self, pixel_values):
        if self.kind == "dinov2":
            return self.backbone(pixel_values=pixel_values).last_hidden_state
        return self.backbone.forward_features(pixel_values)


class Sam2Encoder(nn.Module):
    """SAM2ImagePredictor.set_image, up to its features."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, image):
        backbone = self.model.forward_image(image)
        _, feats, _, _ = self.model._prepare_backbone_features(backbone)
        if self.model.directly_add_no_mem_embed:
            feats[-1] = feats[-1] + self.model.no_mem_embed
        sizes = [(256, 256), (128, 128), (64, 64)]
        maps = [f.permute(1, 2, 0).reshape(1, -1, *s) for f, s in zip(feats, sizes)]
        return maps[2], maps[0], maps[1]


class Sam2Decoder(nn.Module):
    """Point prompts (labels −1 = padding) and an optional mask → three low-res masks."""

    def __init__(self, model):
        super().__init__()
        self.model = model
        self.prompt = model.sam_prompt_encoder

    def forward(self, image_embed, high_res_feats_0, high_res_feats_1, point_coords,
                point_labels, mask_input, has_mask_input):
        p = self.prompt
        coords = (point_coords + 0.5) / 1024.0
        sparse = p.pe_layer._pe_encoding(coords)
        labels = point_labels.unsqueeze(-1).expand_as(sparse)
        sparse = sparse * (labels != -1) + p.not_a_point_embed.weight * (labels == -1)
        for i in range(p.num_point_embeddings):
            sparse = sparse + p.point_embeddings[i].weight * (labels == i)
        has = has_mask_input.reshape(-1, 1, 1, 1)
        dense = has * p.mask_downscaling(mask_input) + (1 - has) * p.no_mask_embed.weight.reshape(1, -1, 1, 1)
        masks, iou, _, _ = self.model.sam_mask_decoder(
            image_embeddings=image_embed,
            image_pe=p.get_dense_pe(),
            sparse_prompt_embeddings=sparse,
            dense_prompt_embeddings=dense,
            multimask_output=True,
            repeat_image=False,
            high_res_features=[high_res_feats_0, high_res_feats_1],
        )
        return masks, iou


def export(module, inputs, path, input_names, output_names, dynamic_axes):
    module.eval()
    with torch.no_grad():
        expected = module(*inputs)
        torch.onnx.export(module, inputs, str(path), input_names=input_names,
                          output_names=output_names, dynamic_axes=dynamic_axes,
                          opset_version=17, do_constant_folding=True)
    import onnxruntime as ort
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {n: t.numpy() for n, t in zip(input_names, inputs)})
    expected = expected if isinstance(expected, tuple) else (expected,)
    for name, e, g in zip(output_names, expected, got):
        print(f"{path.name}: {name} {list(g.shape)}, max |ONNX − PyTorch| = {np.abs(e.numpy() - g).max():.2e}")
    return got


def export_encoder(args, out):
    if args.encoder == "dinov2":
        from transformers import AutoModel
        backbone = AutoModel.from_pretrained(args.dinov2)
        patch = backbone.config.patch_size
    else:
        from core.vision_encoder import pe
        backbone = pe.VisionTransformer.from_config(args.pe_config, pretrained=True)
        patch = backbone.patch_size
    w, h = args.input_size
    image = torch.randn(1, 3, h // patch * patch, w // patch * patch)
    path = out / (args.encoder_file or ("dinov2_vitl14_reg.onnx" if args.encoder == "dinov2" else "pe_spatial.onnx"))
    (tokens,) = export(TokenEncoder(backbone, args.encoder), (image,), path, ["pixel_values"],
                       ["last_hidden_state"], {"pixel_values": {2: "height", 3: "width"},
                                               "last_hidden_state": {1: "tokens"}})
    patches = (image.shape[2] // patch) * (image.shape[3] // patch)
    print(f"{path}: patch {patch}, {tokens.shape[1] - patches} leading tokens → skip_tokens = {tokens.shape[1] - patches}")


def export_sam2(args, out):
    from sam2.build_sam import build_sam2
    model = build_sam2(args.sam2_config, args.sam2_checkpoint, device="cpu")
    stem = Path(args.sam2_checkpoint).stem
    image = torch.randn(1, 3, 1024, 1024)
    embed, f0, f1 = export(Sam2Encoder(model), (image,), out / f"{stem}.encoder.onnx", ["image"],
                           ["image_embed", "high_res_feats_0", "high_res_feats_1"], None)
    inputs = (torch.from_numpy(embed), torch.from_numpy(f0), torch.from_numpy(f1),
              torch.tensor([[[500.0, 400.0], [0.0, 0.0]]]), torch.tensor([[1.0, -1.0]]),
              torch.zeros(1, 1, 256, 256), torch.zeros(1))
    export(Sam2Decoder(model), inputs, out / f"{stem}.decoder.onnx",
           ["image_embed", "high_res_feats_0", "high_res_feats_1", "point_coords", "point_labels",
            "mask_input", "has_mask_input"], ["masks", "iou_predictions"],
           {"point_coords": {1: "points"}, "point_labels": {1: "points"}})


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("models"))
    parser.add_argument("--encoder", choices=["dinov2", "pe", "none"], default="dinov2")
    parser.add_argument("--dinov2", default="facebook/dinov2-with-registers-large")
    parser.add_argument("--pe-config", default="PE-Spatial-G14-448")
    parser.add_argument("--encoder-file", help="file name in --out (default dinov2_vitl14_reg.onnx or pe_spatial.onnx)")
    parser.add_argument("--input-size", type=int, nargs=2, default=[448, 336], metavar=("W", "H"))
    parser.add_argument("--sam2-checkpoint")
    parser.add_argument("--sam2-config", default="configs/sam2.1/sam2.1_hiera_l.yaml")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    if args.encoder != "none":
        export_encoder(args, args.out)
    if args.sam2_checkpoint:
        export_sam2(args, args.out)


if __name__ == "__main__":
    main()
