"""A checkpoint as one self-contained graph: ONNX or TorchScript, normalisation and the
representation's conversions inside.

The exported graph maps raw observed frames ``(B, S, J, 3)`` (axis-angle radians; for an ``xyz``
model the protocol's joint positions in mm) to the predicted frames ``(B, T, J, 3)`` in the same
units, for any batch size B: what `Predictor.predict` returns, in float32. It runs the plain
modules in eval mode (the mlp's training fast path is a training detail; ``models/mlp.py``), and
carries its metadata (METADATA_KEYS: model, protocol, fps, joint names, lengths, representation,
motionpred version) in the file: ONNX ``metadata_props``, TorchScript an extra file
``motionpred.json``.

    export(Predictor.from_checkpoint("runs/x/best.pt"), "x.onnx", "onnx", metadata)
    onnxruntime.InferenceSession("x.onnx").run(None, {"observed": src})[0]   # (B, T, J, 3)
    torch.jit.load("x.pt")(torch.from_numpy(src))

ONNX export uses torch's TorchScript-based exporter (``dynamo=False``): it needs only the ``onnx``
package (``pip install motionpred[export]`` also brings onnxruntime), and it handles every
registered model, the LSTM decoders' loops included, with a dynamic batch axis.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import torch

from motionpred import __version__, representations
from motionpred._io import atomic_path
from motionpred.errors import MotionpredError
from motionpred.predict import Predictor

FORMATS = ("onnx", "torchscript")
ONNX_OPSET = 17  # scaled_dot_product_attention and LayerNormalization need >= 14 / 17
INPUT_NAME, OUTPUT_NAME = "observed", "predicted"
METADATA_FILE = "motionpred.json"  # the TorchScript extra file that holds the metadata
METADATA_KEYS = ("model", "representation", "protocol", "fps", "src_len", "tgt_len", "joint_names",
                 "input", "output", "motionpred_version")


class PredictionGraph(torch.nn.Module):
    """observed (B, S, J, 3) -> predicted (B, T, J, 3): encode, normalise, the model, de-normalise,
    decode; the normaliser's statistics are buffers of the graph."""

    def __init__(self, predictor: Predictor):
        super().__init__()
        self.model = predictor.model
        self.representation = predictor.representation
        self.num_joints = predictor.num_joints
        self.register_buffer("mean", predictor.normalizer.mean.detach().clone())
        self.register_buffer("std", predictor.normalizer.std.detach().clone())

    def forward(self, observed: torch.Tensor) -> torch.Tensor:
        x = representations.encode(observed, self.representation)  # (B, S, D)
        y = self.model((x - self.mean) / self.std) * self.std + self.mean  # (B, T, D)
        return representations.decode(y, self.representation, self.num_joints)  # (B, T, J, 3)


def metadata(predictor: Predictor, protocol: str | None, joint_names: list[str]) -> dict:
    """The facts a user of the exported file needs, as plain JSON values."""
    positions = predictor.representation == representations.POSITIONS
    units = "mm (joint positions, root-relative)" if positions else "rad (axis-angle)"
    return {"model": predictor.name, "representation": predictor.representation, "protocol": protocol,
            "fps": predictor.fps, "src_len": predictor.src_len, "tgt_len": predictor.tgt_len,
            "joint_names": joint_names,
            "input": f"{INPUT_NAME}: (B, {predictor.src_len}, {predictor.num_joints}, 3) float32, {units}",
            "output": f"{OUTPUT_NAME}: (B, {predictor.tgt_len}, {predictor.num_joints}, 3) float32, {units}",
            "motionpred_version": __version__}


def checkpoint_metadata(ckpt: dict, predictor: Predictor) -> dict:
    """metadata() from a checkpoint dict: its protocol and the names of the joints the model sees."""
    names = list(predictor.skeleton.names)
    xyz = ckpt["model"].get("xyz_joints")
    if predictor.representation == representations.POSITIONS and xyz is not None:
        names = [names[j] for j in xyz]
    return metadata(predictor, ckpt.get("data", {}).get("protocol"), names)


def export(predictor: Predictor, out: str | os.PathLike, fmt: str, meta: dict) -> Path:
    """Write `predictor` as `fmt` ("onnx" | "torchscript") to `out` (through a temporary file
    renamed into place); returns the path."""
    if fmt not in FORMATS:
        raise MotionpredError(f"--format: expected one of {', '.join(FORMATS)}, got {fmt!r}")
    if not any(True for _ in predictor.model.parameters()):
        raise MotionpredError(f"{predictor.name}: a model without weights has nothing to export")
    graph = PredictionGraph(predictor).cpu().eval()
    example = torch.zeros(2, predictor.src_len, predictor.num_joints, 3)
    out = Path(out)
    fastpath = torch.backends.mha.get_fastpath_enabled()
    # nn.TransformerEncoderLayer's fused inference kernel has no ONNX form: trace its plain ops
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        return _write(graph, example, out, fmt, meta)
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)


def _write(graph: PredictionGraph, example: torch.Tensor, out: Path, fmt: str, meta: dict) -> Path:
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracer and exporter notes about constants and deprecations
        if fmt == "torchscript":
            traced = torch.jit.trace(graph, example, check_trace=False)
            with atomic_path(out) as tmp:
                torch.jit.save(traced, str(tmp), _extra_files={METADATA_FILE: json.dumps(meta, sort_keys=True)})
            return out
        try:
            import onnx
        except ImportError:
            raise MotionpredError("ONNX export needs the onnx package: pip install 'motionpred[export]'") from None
        with atomic_path(out) as tmp:
            torch.onnx.export(graph, (example,), str(tmp), input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                              dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
                              opset_version=ONNX_OPSET, dynamo=False)
            proto = onnx.load(str(tmp))
            for key, value in meta.items():
                entry = proto.metadata_props.add()
                entry.key, entry.value = key, json.dumps(value)
            onnx.save(proto, str(tmp))
    return out


def read_metadata(path: str | os.PathLike) -> dict:
    """The metadata of an exported file (either format)."""
    path = Path(path)
    if path.suffix == ".onnx":
        import onnx

        return {p.key: json.loads(p.value) for p in onnx.load(str(path), load_external_data=False).metadata_props}
    extra = {METADATA_FILE: ""}
    torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
    return json.loads(extra[METADATA_FILE])
