"""The HTML report of a comparison (issue 12, part 4): one self-contained file that opens from disk.

``index.html`` holds every picture inline (PNG data URIs), so the folder can be mailed, archived
by CI or opened from a file manager without a server. A summary comes first, then the frames,
failing ones first: reference | test | FLIP error | noise significance, with the metrics and
why a frame failed. A few lines of script record, on the body, how many pictures the browser
decoded (``data-images-loaded="n/total"``): what the headless-browser test reads.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.atomic import write_atomically
from pipeline.check.diff import DiffReport, FrameDiff, display, heat

#: The pictures of a frame, in the order shown, with their captions.
PANELS = (
    ("reference", "reference"),
    ("test", "test"),
    ("error", "FLIP error (black 0, white 1)"),
    ("significance", "beyond noise (noise score of 4 x 4 blocks: red 1/3, yellow 2/3, white >= 1)"),
)


def png_bytes(image: np.ndarray) -> bytes:
    """An 8-bit ``(h, w, 3)`` image as PNG bytes."""
    import imageio.v3 as imageio

    return imageio.imwrite("<bytes>", image, extension=".png")


def frame_pictures(pictures: dict[str, np.ndarray]) -> dict[str, bytes]:
    """A frame's pictures (from :func:`pipeline.check.diff.compare_frames`) as PNGs for the report."""
    encoded = {
        "reference": png_bytes(display(pictures["reference"])),
        "test": png_bytes(display(pictures["test"])),
        "error": png_bytes(heat(pictures["error"])),
    }
    if "significance" in pictures:
        encoded["significance"] = png_bytes(heat(pictures["significance"]))
    return encoded


def _metrics_rows(result: FrameDiff) -> str:
    rows = []
    for layer, values in result.metrics.items():
        if layer == "noise":
            continue
        cells = ", ".join(f"{name} {value:g}" for name, value in values.items())
        rows.append(f"<tr><th>{html.escape(layer)}</th><td>{html.escape(cells)}</td></tr>")
    noise = result.metrics.get("noise", {})
    for layer, test in noise.items():
        if layer == "score":
            continue
        where = f"{test['block']} x {test['block']} at ({test['x']}, {test['y']})" if test["block"] else "whole frame"
        rows.append(
            f"<tr><th>noise: {html.escape(layer)}</th><td>score {test['score']:.3f} ({test['statistic']}, "
            f"{test['channel']}, {where}; Z {test['z']:.2f}, limit {test['limit']:.2f})</td></tr>"
        )
    return "\n".join(rows)


def _frame_section(result: FrameDiff, images: dict[str, bytes] | None) -> str:
    verdict = "passes" if result.passed else "DIFFERS"
    anchor = html.escape(result.name)
    parts = [
        f'<section class="frame {"pass" if result.passed else "fail"}" id="{anchor}">',
        f"<h2>{anchor}: {verdict}" + (f" <small>({result.mode} thresholds)</small>" if result.missing is None else "") + "</h2>",
    ]
    if result.missing:
        parts.append(f"<p class=why>{html.escape(result.missing)}</p>")
    if result.words:
        parts.append("<p class=words>" + html.escape("; ".join(result.words)) + "</p>")
    if result.failures:
        parts.append("<ul class=why>" + "".join(f"<li>{html.escape(f)}</li>" for f in result.failures) + "</ul>")
    if images:
        figures = []
        for key, caption in PANELS:
            if key in images:
                data = base64.b64encode(images[key]).decode("ascii")
                figures.append(
                    f'<figure><img alt="{key} of {anchor}" src="data:image/png;base64,{data}">'
                    f"<figcaption>{html.escape(caption)}</figcaption></figure>"
                )
        parts.append('<div class="panels">' + "".join(figures) + "</div>")
    if result.metrics:
        parts.append(f"<table>{_metrics_rows(result)}</table>")
    parts.append("</section>")
    return "\n".join(parts)


STYLE = """
body { font: 14px/1.4 sans-serif; margin: 1.5em; background: #fafafa; color: #222; }
h1 { margin-bottom: 0.2em; } .summary { padding: 0.6em 1em; border-radius: 6px; margin-bottom: 1em; }
.summary.pass { background: #e3f4e1; } .summary.fail { background: #fbe3e1; }
section.frame { background: white; border: 1px solid #ddd; border-left: 6px solid #4a4; padding: 0.5em 1em; margin:
1em 0; }
section.frame.fail { border-left-color: #c33; } .why { color: #a11; }
.panels { display: flex; flex-wrap: wrap; gap: 8px; }
figure { margin: 0; } figcaption { font-size: 12px; color: #555; max-width: 288px; }
img { width: 288px; image-rendering: pixelated; border: 1px solid #ccc; background: #000; }
table { border-collapse: collapse; margin-top: 0.5em; } th, td { text-align: left; padding: 1px 8px; font-size: 12px; }
th { color: #555; font-weight: normal; } code { background: #eee; padding: 0 3px; }
"""

SCRIPT = """
window.addEventListener('load', function () {
  var images = Array.prototype.slice.call(document.images);
  var loaded = images.filter(function (img) { return img.complete && img.naturalWidth > 0; }).length;
  document.body.setAttribute('data-images-loaded', loaded + '/' + images.length);
});
"""


def write_report(
    folder: Path, report: DiffReport, images: dict[str, dict[str, bytes]], title: str, context: dict[str, Any] | None = None
) -> Path:
    """Write ``folder/index.html``; returns its path.

    Args:
        report: the comparison.
        images: frame name -> its PNGs (:func:`frame_pictures`); frames without are shown without pictures.
        title: the page's heading (what was compared).
        context: extra lines for the summary, name -> value (the bless command, the provenance).
    """
    summary = report.as_dict()
    order = sorted(report.frames, key=lambda f: (f.passed, f.frame if f.frame is not None else -1, f.name))
    status = "pass" if report.passed else "fail"
    lines = [
        f"<p><b>{summary['failed']} of {summary['frames']} frame(s) differ</b>; "
        f"{summary['frames_per_second']} frames per second compared.</p>"
    ]
    failing = [f'<a href="#{html.escape(f.name)}">{html.escape(f.name)}</a>' for f in order if not f.passed]
    if failing:
        lines.append("<p>Differ: " + ", ".join(failing) + "</p>")
    for name, value in (context or {}).items():
        text = value if isinstance(value, str) else json.dumps(value, sort_keys=True)
        lines.append(f"<p>{html.escape(name)}: <code>{html.escape(text)}</code></p>")
    thresholds = ", ".join(f"{k} {v:g}" for k, v in summary["thresholds"].items())
    lines.append(f"<p><small>thresholds: {html.escape(thresholds)}</small></p>")
    page = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{STYLE}</style><script>{SCRIPT}</script></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f'<div class="summary {status}">' + "\n".join(lines) + "</div>",
    ]
    page += [_frame_section(result, images.get(result.name)) for result in order]
    page.append("</body></html>")
    path = Path(folder) / "index.html"
    write_atomically(path, "\n".join(page) + "\n")
    return path
