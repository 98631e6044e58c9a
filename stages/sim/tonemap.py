"""Lookup tables between 8-bit sRGB and linear light, with a filmic shoulder for the lit renderer."""

from __future__ import annotations

import numpy as np

WHITE = 2.5  # linear value mapped to full white by the extended Reinhard curve
BINS_PER_UNIT = 8192  # fine enough that the darkest bins step by under one 8-bit level


def decode_lut() -> np.ndarray:
    """(256,) float32: sRGB 8-bit -> linear [0, 1]."""
    c = np.arange(256, dtype=np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def tone(x: np.ndarray, white: float = WHITE) -> np.ndarray:
    """Extended Reinhard: ~linear in the shadows, a soft shoulder, `white` -> 1."""
    return x * (1 + x / white**2) / (1 + x)


def encode_lut(white: float = WHITE) -> tuple[np.ndarray, float]:
    """(table, scale): linear x >= 0 -> table[min(int(x * scale), len - 1)] as 8-bit sRGB."""
    x = (np.arange(int(white * BINS_PER_UNIT) + 1, dtype=np.float64) + 0.5) / BINS_PER_UNIT
    y = np.clip(tone(x, white), 0, 1)
    s = np.where(y <= 0.0031308, 12.92 * y, 1.055 * y ** (1 / 2.4) - 0.055)
    return np.round(s * 255).astype(np.uint8), float(BINS_PER_UNIT)
