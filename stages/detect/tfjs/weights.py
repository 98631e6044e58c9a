"""The weights manifest of a TF.js model: shards decoded to numpy (float16 and uint8/16 quantisation)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from pipeline.errors import UserError

# ---------------------------------------------------------------- weights

_VALUE_BYTES = {"float32": 4, "int32": 4, "bool": 1, "uint8": 1, "uint16": 2, "float16": 2}


def decode_weights(manifest: list, data: bytes, source: str) -> dict[str, np.ndarray]:
    """Weights of a TF.js manifest from the concatenated shard bytes (float16 / uint8 / uint16 dequantised)."""
    out: dict[str, np.ndarray] = {}
    offset = 0
    try:
        specs = [w for group in manifest for w in group["weights"]]
    except (TypeError, KeyError) as exc:
        raise UserError(f"{source}: weightsManifest is malformed ({exc!r})") from None
    for spec in specs:
        try:
            name, dtype, shape = spec["name"], spec["dtype"], [int(d) for d in spec["shape"]]
        except (TypeError, KeyError, ValueError) as exc:
            raise UserError(f"{source}: malformed weight entry {spec!r} ({exc!r})") from None
        quant = spec.get("quantization")
        count = math.prod(shape)
        qdtype = quant["dtype"] if quant else dtype
        if qdtype not in _VALUE_BYTES or dtype not in ("float32", "int32", "bool"):
            raise UserError(f"{source}: weight {name}: unsupported dtype {dtype} (stored as {qdtype})")
        nbytes = count * _VALUE_BYTES[qdtype]
        if offset + nbytes > len(data):
            raise UserError(f"{source}: weight data too short: {name} needs bytes {offset}..{offset + nbytes} "
                            f"but the shards hold {len(data)}")
        raw = np.frombuffer(data, dtype="<" + {"float32": "f4", "int32": "i4", "bool": "u1", "uint8": "u1",
                                                "uint16": "u2", "float16": "f2"}[qdtype], count=count, offset=offset)
        offset += nbytes
        if quant and qdtype == "float16":
            if dtype != "float32":
                raise UserError(f"{source}: weight {name}: float16 quantisation of {dtype}")
            arr = raw.astype(np.float32)
        elif quant:
            deq = raw.astype(np.float64) * float(quant["scale"]) + float(quant["min"])
            arr = deq.astype(np.float32) if dtype == "float32" else np.round(deq).astype(np.int32)
        else:
            arr = raw.astype(bool) if dtype == "bool" else raw.copy()
        out[name] = arr.reshape(shape)
    if offset != len(data):
        raise UserError(f"{source}: weight shards hold {len(data)} bytes but the manifest describes {offset}")
    return out


def read_model_files(model_json: Path) -> tuple[dict, dict[str, np.ndarray]]:
    """The parsed model.json and its decoded weights (shard paths relative to the json); UserError names the file."""
    model_json = Path(model_json)
    source = model_json.name
    try:
        spec = json.loads(model_json.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{source}: cannot read the model json: {exc}") from None
    if not isinstance(spec, dict):
        raise UserError(f"{source}: not a TF.js graph model (top level is not an object)")
    manifest = spec.get("weightsManifest", [])
    chunks = []
    try:
        paths = [p for group in manifest for p in group["paths"]]
    except (TypeError, KeyError) as exc:
        raise UserError(f"{source}: weightsManifest is malformed ({exc!r})") from None
    for p in paths:
        shard = model_json.parent / p
        try:
            chunks.append(shard.read_bytes())
        except OSError as exc:
            raise UserError(f"{source}: cannot read weight shard {shard.name}: {exc.strerror or exc}") from None
    weights = decode_weights(manifest, b"".join(chunks), f"{source} ({', '.join(paths) or 'no shards'})")
    return spec, weights
