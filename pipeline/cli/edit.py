"""``crackle edit``: place, shape, time and look at a scene's cracks in the browser."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from pipeline.cli.options import atlas_option, cache_options, variant_option
from pipeline.cli.output import atlas_of, stage_cache
from pipeline.errors import CrackleError


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port < 65536:
        raise argparse.ArgumentTypeError(f"{port} is not a port number (0-65535; 0: any free port)")
    return port


#: How often the editor's main thread wakes to take a Ctrl-C delivered to another thread (seconds).
WAKE_SECONDS = 0.25


def command_edit(arguments: argparse.Namespace) -> int:
    from pipeline.edit.session import EditSession

    path = Path(arguments.scene)
    if not path.is_file():
        raise CrackleError(f"{path}: no such scene file")
    cache = stage_cache(arguments)
    session = EditSession(path, atlas_of(arguments), cache)
    variant = None
    if not arguments.no_preview:
        from pipeline.render.variants import choose_variant

        variant = choose_variant(arguments.variant or session.snapshot.scene.render.variant)
    from pipeline.edit.server import Editor

    editor = Editor(session, arguments.host, arguments.port, variant)
    port = editor.server.get_port()
    url = f"http://{arguments.host if arguments.host != '0.0.0.0' else '127.0.0.1'}:{port}"
    # viser moves on to the next free port when the one asked for is taken: say so.
    taken = f" (port {arguments.port} was taken)" if arguments.port and port != arguments.port else ""
    # Ctrl-C stops the editor even where it was started with SIGINT ignored (a background job of
    # a script, a test runner's worker): Python keeps an ignored SIGINT ignored, and then nothing
    # would stop it but a kill, which saves nothing.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        # Inside the try: a Ctrl-C right after the address is printed still stops cleanly.
        print(f"crackle edit: {path} at {url}{taken} (Ctrl-C stops; save from the page)", file=sys.stderr, flush=True)
        print(f"crackle edit: the template editor at {editor.template_url()}", file=sys.stderr, flush=True)
        if not arguments.no_browser:
            import webbrowser

            webbrowser.open(url)
        while True:
            # Short sleeps: the kernel may hand Ctrl-C's SIGINT to any of the server's threads, and
            # Python then raises KeyboardInterrupt here only when the main thread next wakes (a
            # 3600 s sleep kept the editor running: the Ctrl-C test hung about once in 60 runs).
            time.sleep(WAKE_SECONDS)
    except KeyboardInterrupt:
        pass
    finally:
        editor.close()
        kept = session.keep_unsaved()
        cache.record_run("edit")
        if kept is not None:
            print(f"crackle edit: unsaved changes kept in {kept} ({path} is as last saved)", file=sys.stderr)
        else:
            print(f"crackle edit: {path} is saved", file=sys.stderr)
    return 0


def register(commands: argparse._SubParsersAction) -> None:
    edit = commands.add_parser(
        "edit",
        help="edit a scene's cracks in the browser: click to place, sliders to shape, a timeline, previews",
        description=(
            "Serve a local web page showing the scene: click on an object to anchor a crack there, shape it with "
            "the page's controls, scrub its growth, preview it with Mitsuba, save the scene file (its comments "
            "and layout kept). Geometry goes through the render's stage cache: what the page shows is what "
            "`crackle render` renders. Unsaved changes are kept in SCENE.unsaved.toml when the editor stops."
        ),
    )
    edit.add_argument("scene", metavar="SCENE", help="the scene file (.toml)")
    edit.add_argument(
        "--port",
        type=_port,
        default=8080,
        help="port to serve on (default 8080; the next free one when it is taken; 0: any free port)",
    )
    edit.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to serve on (default 127.0.0.1: this machine only; the page can change files)",
    )
    edit.add_argument("--no-browser", action="store_true", help="do not open a browser tab")
    edit.add_argument("--no-preview", action="store_true", help="no Mitsuba previews (geometry only)")
    variant_option(edit)
    atlas_option(edit)
    cache_options(edit)
    edit.set_defaults(run=command_edit)
