"""``crackle preview``: a PNG, a contact sheet or a movie of EXR frames."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pipeline.cli.options import finite, frame_range, positive, positive_int, quiet_option
from pipeline.cli.output import check_writable_folder, progress_for
from pipeline.errors import CrackleError


def command_preview(arguments: argparse.Namespace) -> int:
    from pipeline.preview import PreviewSettings, preview

    out = Path(arguments.output)
    check_writable_folder(out.parent if str(out.parent) else Path("."), "-o")
    if out.exists() and out.is_dir():
        raise CrackleError(f"-o {out}: is a folder; give a file name ending in .png, .gif or .mp4")
    settings = PreviewSettings(arguments.layer, arguments.exposure, arguments.view, arguments.columns, arguments.fps)
    written = preview(Path(arguments.source), out, settings, arguments.sheet, arguments.frames, progress_for(arguments))
    if arguments.json:
        print(json.dumps(written))
    else:
        print(
            f"wrote {written['output']}: {written['kind']} of {written['frames']} frame(s), "
            f"{written['size'][0]} x {written['size'][1]} pixels ({arguments.layer}, {arguments.view} view, "
            f"exposure {arguments.exposure:+g})"
        )
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    look = commands.add_parser(
        "preview",
        help="a tone-mapped PNG, a contact sheet or a movie (GIF, MP4) of EXR frames",
        description="Show EXR frames: one frame as a PNG, a folder as a labelled contact "
        "sheet (--sheet) or as a movie (.gif, .mp4 through imageio-ffmpeg).",
    )
    look.add_argument("source", metavar="SEQUENCE_OR_EXR", help="an EXR frame or a folder of frames")
    look.add_argument("-o", "--output", metavar="OUT.png|OUT.gif|OUT.mp4", required=True, help="the picture or movie to write")
    look.add_argument("--sheet", action="store_true", help="a contact sheet of the frames, each labelled with its number")
    look.add_argument("--columns", type=positive_int, metavar="N", help="columns of the contact sheet (default: about square)")
    look.add_argument("--exposure", type=finite, default=0.0, metavar="EV", help="stops up (+) or down (-) (default 0)")
    look.add_argument(
        "--view",
        choices=("srgb", "aces2", "filmic"),
        default="srgb",
        help="view transform: srgb (clip, sRGB curve; default) or aces2 (OpenColorIO's ACES 2.0 SDR view; filmic: the same)",
    )
    look.add_argument(
        "--layer",
        choices=("beauty", "noisy", "albedo", "N", "depth", "crack"),
        default="beauty",
        help="which layer to show (default: the beauty)",
    )
    look.add_argument("--frames", type=frame_range, metavar="A-B", help="only these frames of a folder")
    look.add_argument("--fps", type=positive, metavar="F", help="movie frame rate (default: the frames' fps header)")
    look.add_argument("--json", action="store_true", help="one JSON line instead of the summary")
    quiet_option(look)
    look.set_defaults(run=command_preview)
