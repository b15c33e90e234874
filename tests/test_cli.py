"""The command line: subcommands, output, and clean failures (exit 2, no traceback, no file)."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import ATLAS_ROOT
from helpers.cli import run_crackle

from pipeline.cli import main

run = run_crackle


def test_help_lists_the_subcommands() -> None:
    result = run("--help")
    assert result.returncode == 0 and "atlas" in result.stdout
    atlas_help = run("atlas", "--help")
    assert all(action in atlas_help.stdout for action in ("list", "show", "build"))


def test_atlas_list_has_one_row_per_template(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["atlas", "--atlas", str(ATLAS_ROOT), "list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].split()[:4] == ["material", "name", "nodes", "arcs"]
    rows = [line.split() for line in lines[1:]]
    assert len(rows) == len(list(ATLAS_ROOT.glob("*/*.toml")))
    star = next(r for r in rows if r[:2] == ["glass", "star"])
    assert int(star[2]) > 100 and int(star[3]) >= int(star[2]) - 1


def test_atlas_show_draws_a_png(tmp_path: Path) -> None:
    output = tmp_path / "star.png"
    result = run("atlas", "show", "glass/star", "-o", str(output), env={"CRACKLE_ATLAS": str(ATLAS_ROOT)})
    assert result.returncode == 0, result.stderr
    assert output.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert output.stat().st_size > 20_000


@pytest.mark.parametrize(
    "args,message",
    [
        (["atlas", "show", "glass/stra", "-o", "OUT/x.png"], "did you mean 'star'"),
        (["atlas", "show", "glass/star", "-o", "OUT/x.jpg"], "give a file name ending in .png"),
        (["atlas", "build", "--recipes", "OUT/none.toml"], "none.toml: cannot read the recipe file: No such file or directory"),
    ],
)
def test_failures_exit_2_with_a_message_and_no_file(tmp_path: Path, args: list[str], message: str) -> None:
    args = [a.replace("OUT", str(tmp_path)) for a in args]
    result = run(*args, env={"CRACKLE_ATLAS": str(ATLAS_ROOT)})
    assert result.returncode == 2
    assert message in result.stderr and result.stderr.startswith("crackle: error:")
    assert "Traceback" not in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_an_invalid_atlas_file_is_reported_not_raised(tmp_path: Path) -> None:
    (tmp_path / "glass").mkdir()
    (tmp_path / "glass" / "bad.toml").write_text('format = "crackle.template"\nversion = 1\n')
    result = run("atlas", "--atlas", str(tmp_path), "list")
    assert result.returncode == 2
    assert "bad.toml: name: must be lower-case" in result.stderr and "Traceback" not in result.stderr


def test_atlas_build_writes_every_recipe(tmp_path: Path) -> None:
    result = run("atlas", "--atlas", str(tmp_path), "build", "--recipes", str(ATLAS_ROOT / "recipes.toml"))
    assert result.returncode == 0, result.stderr
    assert len(list(tmp_path.glob("*/*.toml"))) == len(list(ATLAS_ROOT.glob("*/*.toml")))
    assert "built" in result.stdout.splitlines()[-1]


def test_usage_errors_exit_2() -> None:
    assert run("atlas", "show").returncode == 2
    assert run("teleport").returncode == 2
