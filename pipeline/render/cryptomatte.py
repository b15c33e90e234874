"""Cryptomatte ID mattes (Psyop's specification 1.1.0): names to IDs, ranked layers, the header.

Numpy and ``mmh3`` only: a renderer hands over, per pixel, the share of its camera samples that
each name covers (its coverage, in [0, 1]); this module ranks them and writes the layers and
metadata a compositor's Cryptomatte reader expects:

* an ID is MurmurHash3_x86_32 of the name (seed 0) as a float32, its exponent clamped to
  [1, 254] so that no ID is a NaN, an infinity or a denormal (``uint32_to_float32``);
* ``<Type>00.RGBA`` holds (ID rank 0, coverage rank 0, ID rank 1, coverage rank 1), ``<Type>01``
  ranks 2 and 3, and so on (:data:`RANKS` ranks: the specification's suggested 6);
* a sample on no object (the environment) has ID 0, ranked like the others, so a pixel's
  coverages sum to its alpha;
* the header gives ``cryptomatte/<key>/name``, ``hash``, ``conversion`` and ``manifest`` (the
  names and their IDs as 8 hex digits of the float's bits), ``<key>`` the first 7 hex digits of
  the type name's own hash.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import mmh3
import numpy as np

from pipeline.layers import CRYPTO_RANKS, CRYPTO_TYPES, crypto_layer_names
from pipeline.materials import kind_names
from pipeline.scene.model import Scene

#: ID/coverage pairs per pixel: three RGBA layers.
RANKS = CRYPTO_RANKS
#: The matte types crackle writes, in file order: objects (and their crack walls), materials.
TYPES = CRYPTO_TYPES


def name_hash(name: str) -> int:
    """MurmurHash3_x86_32 of ``name``'s UTF-8 bytes, seed 0, unsigned."""
    return int(mmh3.hash(name.encode("utf-8"), 0, signed=False))


def id_bits(name: str) -> int:
    """The 32 bits of ``name``'s ID as a float: its hash with the exponent clamped to [1, 254]."""
    value = name_hash(name)
    exponent = min(max((value >> 23) & 0xFF, 1), 254)
    return (value & 0x807FFFFF) | (exponent << 23)


def name_id(name: str) -> np.float32:
    """``name``'s ID, the float32 a Cryptomatte layer stores."""
    return np.array([id_bits(name)], dtype=np.uint32).view(np.float32)[0]


def layer_key(type_name: str) -> str:
    """The 7-character metadata key of a matte type: the first hex digits of its name's hash."""
    return f"{name_hash(type_name):08x}"[:7]


def manifest(names: Sequence[str]) -> str:
    """The JSON manifest: each name and its ID's bits as 8 hex digits."""
    return json.dumps({name: f"{id_bits(name):08x}" for name in names}, sort_keys=True, separators=(",", ":"))


def header_attributes(type_name: str, names: Sequence[str]) -> dict[str, str]:
    """The EXR header attributes of one matte type (specification, "Metadata")."""
    prefix = f"cryptomatte/{layer_key(type_name)}"
    return {
        f"{prefix}/name": type_name,
        f"{prefix}/hash": "MurmurHash3_32",
        f"{prefix}/conversion": "uint32_to_float32",
        f"{prefix}/manifest": manifest(names),
    }


def ranked_layers(type_name: str, coverage: np.ndarray, names: Sequence[str], ranks: int = RANKS) -> dict[str, np.ndarray]:
    """The ranked ID/coverage layers of one matte type.

    Args:
        type_name: ``CryptoObject`` or ``CryptoMaterial``.
        coverage: ``(h, w, n)`` the share of each pixel's samples on each of ``names``; what is
            left of 1 (samples on no name) is the background's, ID 0.
        names: the ``n`` names.
        ranks: ID/coverage pairs kept per pixel (the rest, the smallest, are dropped).

    Returns:
        layer name -> ``(h, w, 4)`` float32 (ID, coverage, ID, coverage), largest coverage first;
        a rank no name fills has ID 0 and coverage 0. Ties keep the names' order.
    """
    coverage = np.asarray(coverage, dtype=np.float64)
    height, width, count = coverage.shape
    if count != len(names):
        raise ValueError(f"{count} coverage channels for {len(names)} names")
    background = np.clip(1.0 - coverage.sum(axis=-1, keepdims=True), 0.0, 1.0)
    shares = np.concatenate([coverage, background], axis=-1)
    ids = np.array([name_id(name) for name in names] + [np.float32(0.0)], dtype=np.float32)
    # Largest first, stable: equal shares keep the names' order (background last).
    order = np.argsort(-shares, axis=-1, kind="stable")[..., :ranks]
    kept = np.take_along_axis(shares, order, axis=-1)
    kept_ids = np.where(kept > 0, ids[order], np.float32(0.0))
    names_out = crypto_layer_names(type_name, ranks)
    pad = 2 * len(names_out) - order.shape[-1]
    pairs = np.stack([kept_ids, kept.astype(np.float32)], axis=-1).reshape(height, width, -1)
    if pad:
        pairs = np.concatenate([pairs, np.zeros((height, width, 2 * pad), np.float32)], axis=-1)
    return {name: np.ascontiguousarray(pairs[..., 4 * k : 4 * k + 4]) for k, name in enumerate(names_out)}


def part_names(scene: Scene) -> list[str]:
    """The names of the parts a renderer tells apart, in its order: each object's surface
    (``<object>``), then its crack walls (``<object>/crack``), object by object."""
    return [name for spec in scene.objects for name in (spec.name, f"{spec.name}/crack")]


def part_materials(scene: Scene) -> list[str]:
    """The material name of each part of :func:`part_names`: scenes give materials by kind, so a
    material is named by its kind (``glass``), and a second, different one of the same kind by
    its kind and a number (``glass_2``), in the order the parts come."""
    parts = [material for spec in scene.objects for material in (spec.material, spec.crack_material)]
    named = kind_names((material, material.type) for material in parts)
    return [named[material] for material in parts]


def frame_mattes(scene: Scene, coverage: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The Cryptomatte layers and header attributes of one frame.

    Args:
        coverage: ``(h, w, 2 n)`` each part's share of each pixel's samples (:func:`part_names`
            order, ``n`` objects), as the renderer's ``cryptomatte`` layer holds it.

    Returns:
        ``(layers, header)``: ``CryptoObject00`` ... and ``CryptoMaterial00`` ... -> ``(h, w, 4)``,
        and both types' metadata.
    """
    objects, materials = part_names(scene), part_materials(scene)
    coverage = np.asarray(coverage, dtype=np.float64)
    distinct = list(dict.fromkeys(materials))
    by_material = np.zeros((len(objects), len(distinct)))
    by_material[np.arange(len(objects)), [distinct.index(name) for name in materials]] = 1.0
    layers = {
        **ranked_layers("CryptoObject", coverage, objects),
        **ranked_layers("CryptoMaterial", coverage @ by_material, distinct),
    }
    header = {**header_attributes("CryptoObject", objects), **header_attributes("CryptoMaterial", distinct)}
    return layers, header
