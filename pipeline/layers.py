"""The one registry of image layers a frame can carry: names, channels, types, meaning.

The scene model takes the names users may request (:data:`AOVS`) from here, the EXR writer the
channel names and types, a renderer backend what each layer must contain. Channel names follow
VFX conventions (``layer.channel``, the beauty unprefixed) so that standard tools read them.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The Cryptomatte matte types a frame carries with ``cryptomatte`` (pipeline.render.cryptomatte),
#: and the ID/coverage ranks of each (the specification's suggested 6: three RGBA layers).
CRYPTO_TYPES: tuple[str, ...] = ("CryptoObject", "CryptoMaterial")
CRYPTO_RANKS = 6


def crypto_layer_names(type_name: str, ranks: int = CRYPTO_RANKS) -> tuple[str, ...]:
    """``<type>00``, ``<type>01``, ...: the RGBA layers of ``ranks`` ID/coverage pairs."""
    return tuple(f"{type_name}{k:02d}" for k in range(-(-ranks // 2)))


@dataclass(frozen=True)
class Layer:
    """One layer of a frame.

    Attributes:
        name: the layer name (channel prefix); ``""`` for the beauty.
        channels: channel suffixes in file order.
        half: stored as 16-bit float (pictures) rather than 32-bit (data).
        requestable: a scene can ask for it in ``render.aovs``.
        meaning: one line for the documentation and the EXR header.
    """

    name: str
    channels: tuple[str, ...]
    half: bool
    requestable: bool
    meaning: str

    def channel_names(self) -> tuple[str, ...]:
        return tuple(f"{self.name}.{c}" if self.name else c for c in self.channels)


LAYERS: dict[str, Layer] = {
    layer.name or "beauty": layer
    for layer in (
        Layer(
            "",
            ("R", "G", "B", "A"),
            True,
            False,
            "the image: denoised when the denoiser ran (header 'denoiser'), else the raw render",
        ),
        Layer("noisy", ("R", "G", "B", "A"), True, False, "the raw render before denoising; present only when denoised"),
        Layer(
            "albedo",
            ("R", "G", "B"),
            False,
            True,
            "albedo at the first non-specular hit, times the tint of the specular chain before it",
        ),
        Layer(
            "N",
            ("X", "Y", "Z"),
            False,
            True,
            "world-space shading normal at the first non-specular hit (0 where the path leaves the scene)",
        ),
        Layer("depth", ("Z",), False, True, "distance from the camera to the first hit, world units (0: nothing hit)"),
        Layer(
            "crack",
            ("Y",),
            False,
            True,
            "share of samples whose path meets a crack wall on its specular chain, up to its first non-specular hit",
        ),
        # A request only: the renderer hands over each name's coverage, the writer stores the
        # ranked layers below (pipeline.render.cryptomatte).
        Layer(
            "cryptomatte",
            (),
            False,
            True,
            "Cryptomatte ID mattes (Psyop's specification 1.1.0): CryptoObject00-02 (names <object> and "
            "<object>/crack; <object>/piece_<id> and <object>/piece_<id>/crack for an object in pieces) and "
            "CryptoMaterial00-02, ranked ID/coverage pairs, manifests in the header",
        ),
        *(
            Layer(
                name,
                ("R", "G", "B", "A"),
                False,
                False,
                f"{kind} ranks {2 * rank} and {2 * rank + 1}: ID (MurmurHash3 as float32), coverage, ID, coverage",
            )
            for kind in CRYPTO_TYPES
            for rank, name in enumerate(crypto_layer_names(kind))
        ),
        # Reference renders only (``variance=True``): the noise each pixel's value carries, for
        # comparisons that tell Monte Carlo noise from change (pipeline.check.diff). Half floats:
        # a variance below half's range (6e-8) is far inside the comparison's tolerance anyway.
        Layer(
            "variance",
            ("R", "G", "B"),
            True,
            False,
            "variance of the raw render's pixel mean, from its samples' second moments: (E[x^2] - E[x]^2) / (spp - 1)",
        ),
        *(
            Layer(f"variance.{name}", channels, True, False, f"variance of the {name} layer's pixel mean, as the beauty's")
            for name, channels in (("albedo", ("R", "G", "B")), ("N", ("X", "Y", "Z")), ("depth", ("Z",)), ("crack", ("Y",)))
        ),
    )
}

#: The layers a scene may request in ``render.aovs``, in file order.
AOVS: tuple[str, ...] = tuple(name for name, layer in LAYERS.items() if layer.requestable)
#: Layers the denoiser needs as guides.
DENOISER_GUIDES: tuple[str, ...] = ("albedo", "N")
#: Layer -> the layer holding its variance (frames rendered with ``variance=True``); the beauty's
#: variance is that of the raw render (``noisy`` when denoised).
VARIANCE_OF: dict[str, str] = {"beauty": "variance", **{name: f"variance.{name}" for name in AOVS if LAYERS[name].channels}}
#: Requestable layers that are no per-pixel mean of one value per sample (no moments, no variance).
RANKED: tuple[str, ...] = ("cryptomatte",)


#: The header attributes crackle writes into every frame (beside OpenEXR's own), and what each says.
HEADER_ATTRIBUTES: dict[str, str] = {
    "frame": "the frame number",
    "crackLod": (
        "how each crack of an object that may draw maps was drawn in this frame: JSON, `<object>.cracks[k]` -> "
        '"geometry" (carved) or "maps" (issue 39; see `lod` in scenes/README.md); absent where every crack is carved'
    ),
    "fps": "frames per second of the sequence",
    "time": "the frame's time, seconds (frame / fps): the time the cracks were grown to",
    "software": "crackle and its version",
    "seed": "the sampler seed of the frame (from the scene's seed and the frame number)",
    "scene": "the scene's name",
    "sceneHash": "digest of the scene file's content",
    "denoiser": "the denoiser and its quality, or none",
    "layers": "the layers the file holds and what its RGBA is (denoised beauty or raw render)",
    "renderer": "the renderer and its version",
    "variant": "the Mitsuba variant that rendered the frame",
    "sampler": "the sample generator",
    "spp": "samples per pixel of the beauty",
    "sampling": "how the samples were drawn (passes of the sampler)",
    "guideSpp": "samples per pixel of the guide pass (albedo, N, depth, crack, mattes)",
    "guideSampling": "how the guide pass's samples were drawn",
    "integrator": "the integrator of the beauty",
    "maxDepth": "longest light path, bounces",
    "auxNormal": "which normal the N layer holds (the specular chain's first non-specular hit, or the first hit)",
    "clamp": "largest sample value kept (0: none)",
    "colorSpace": "the colour space of the colour layers (OpenColorIO's name); normals, depth, masks and mattes are data",
    "chromaticities": "the colour space's primaries and white point (OpenEXR's standard attribute)",
    "variance": "present in reference frames: how the variance.* layers were computed",
    "renderKey": "the stage cache's key of the frame: the same key, the same pixels",
    "pixelsSha256": "SHA-256 of the pixels, so a damaged or truncated frame is found",
    "cryptomatte/<key>/name": "a Cryptomatte type's name (CryptoObject, CryptoMaterial); <key>: its hash's first 7 hex digits",
    "cryptomatte/<key>/hash": "MurmurHash3_32",
    "cryptomatte/<key>/conversion": "uint32_to_float32",
    "cryptomatte/<key>/manifest": "JSON: every name of the type and its ID as 8 hex digits",
}


def reference() -> str:
    """``docs/reference/exr-layers.md``: every layer and header attribute, from this registry."""
    lines = [
        "# EXR layers and header attributes",
        "",
        "Generated from `pipeline/layers.py` (`.venv/bin/python -m pipeline.layers > docs/reference/exr-layers.md`).",
        "A frame is one multi-layer OpenEXR file (`renders/<scene>/<scene>.<frame>.exr`), ZIP-compressed scan lines;",
        "channel names follow VFX conventions (`layer.channel`, the beauty unprefixed). `render.aovs` asks for the",
        "requestable ones.",
        "",
        "| layer | channels | stored as | in `render.aovs` | meaning |",
        "| --- | --- | --- | --- | --- |",
    ]
    for name, layer in LAYERS.items():
        channels = (
            ", ".join(f"`{channel}`" for channel in layer.channel_names()) or "(the CryptoObject and CryptoMaterial layers)"
        )
        kind = "half" if layer.half else "float"
        lines.append(f"| `{name}` | {channels} | {kind} | {'yes' if layer.requestable else 'no'} | {layer.meaning} |")
    lines += ["", "| header attribute | meaning |", "| --- | --- |"]
    lines += [f"| `{name}` | {meaning} |" for name, meaning in HEADER_ATTRIBUTES.items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(reference(), end="")
