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
from collections.abc import Iterable, Mapping, Sequence

import mmh3
import numpy as np

from pipeline.geometry.object_frame import ObjectFrame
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


def named_pieces(objects: Iterable[ObjectFrame]) -> dict[str, tuple[int, ...]]:
    """Object name -> the ids of the pieces its mattes name (:attr:`ObjectFrame.named_pieces`),
    for the objects that have pieces."""
    return {item.name: tuple(item.named_pieces) for item in objects if item.named_pieces}


def piece_name(object_name: str, piece: int) -> str:
    """A piece's matte name, as export names its prim: ``<object>/piece_<id>``."""
    return f"{object_name}/piece_{piece}"


def part_names(scene: Scene, pieces: Mapping[str, Sequence[int]] | None = None) -> list[str]:
    """The names of the parts a renderer tells apart, in its order, object by object: the
    object's surface (``<object>``), its crack walls (``<object>/crack``), then, for an object
    split into ``pieces`` (object name -> ids, :func:`named_pieces`), each piece's surface
    (``<object>/piece_<id>``) and crack walls (``<object>/piece_<id>/crack``). A piece's faces
    are the piece's; ``<object>`` keeps only faces of a piece no id names (none, as a rule)."""
    pieces = pieces or {}
    names = []
    for spec in scene.objects:
        names += [spec.name, f"{spec.name}/crack"]
        for piece in pieces.get(spec.name, ()):
            names += [piece_name(spec.name, piece), f"{piece_name(spec.name, piece)}/crack"]
    return names


def part_materials(scene: Scene, pieces: Mapping[str, Sequence[int]] | None = None) -> list[str]:
    """The material name of each part of :func:`part_names`: scenes give materials by kind, so a
    material is named by its kind (``glass``), and a second, different one of the same kind by
    its kind and a number (``glass_2``), in the order the parts come."""
    pieces = pieces or {}
    parts = [
        material
        for spec in scene.objects
        for _ in range(1 + len(pieces.get(spec.name, ())))
        for material in (spec.material, spec.crack_material)
    ]
    named = kind_names((material, material.type) for material in parts)
    return [named[material] for material in parts]


def face_parts(names: Sequence[str], object_name: str, labels: np.ndarray | None, crack: bool, faces: int) -> np.ndarray:
    """``(faces,)`` uint32 the index in ``names`` (:func:`part_names`) of the part each face of
    one of an object's meshes belongs to: its surface (``crack`` False) or crack walls.

    Args:
        labels: ``(faces,)`` the piece id of each face, or None for an object without pieces.
    """
    suffix = "/crack" if crack else ""
    index = {name: k for k, name in enumerate(names)}
    whole = index[object_name + suffix]
    if labels is None or not len(labels):
        return np.full(faces, whole, dtype=np.uint32)
    ids, inverse = np.unique(np.asarray(labels), return_inverse=True)
    slots = np.array([index.get(piece_name(object_name, int(piece)) + suffix, whole) for piece in ids], dtype=np.uint32)
    return slots[inverse.ravel()]


def frame_mattes(
    scene: Scene, coverage: np.ndarray, pieces: Mapping[str, Sequence[int]] | None = None
) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The Cryptomatte layers and header attributes of one frame.

    Args:
        coverage: ``(h, w, p)`` each part's share of each pixel's samples (:func:`part_names`
            order), as the renderer's ``cryptomatte`` layer holds it.
        pieces: the objects' named pieces (:func:`named_pieces` of the frame's objects).

    Returns:
        ``(layers, header)``: ``CryptoObject00`` ... and ``CryptoMaterial00`` ... -> ``(h, w, 4)``,
        and both types' metadata.
    """
    objects, materials = part_names(scene, pieces), part_materials(scene, pieces)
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
