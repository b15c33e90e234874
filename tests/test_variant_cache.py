"""Issue 34: the variant probe's verdict is kept per machine and library versions."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.render import variants


@pytest.fixture
def verdicts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "deep" / "variants.json"
    monkeypatch.setenv("CRACKLE_VARIANT_CACHE", str(path))
    return path


def counting_probe(answers: dict[str, bool | None]):
    calls: list[str] = []

    def probe(variant: str) -> bool | None:
        calls.append(variant)
        return answers[variant]

    return probe, calls


@pytest.mark.parametrize("works", [True, False])
def test_a_verdict_is_probed_once_then_read(verdicts: Path, works: bool) -> None:
    probe, calls = counting_probe({"llvm_ad_rgb": works})
    assert variants.cached_probe("llvm_ad_rgb", probe) is works
    assert variants.cached_probe("llvm_ad_rgb", probe) is works
    assert calls == ["llvm_ad_rgb"]
    stored = json.loads(verdicts.read_text())
    assert stored == {variants.machine_key(): {"llvm_ad_rgb": works}}


def test_a_changed_machine_key_probes_again(verdicts: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    probe, calls = counting_probe({"llvm_ad_rgb": True})
    variants.cached_probe("llvm_ad_rgb", probe)
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "7")  # another device set: another machine for the probe
    variants.cached_probe("llvm_ad_rgb", probe)
    assert calls == ["llvm_ad_rgb", "llvm_ad_rgb"]
    assert list(json.loads(verdicts.read_text())) == [variants.machine_key()]  # only this machine's kept


def test_the_key_follows_the_llvm_library(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    library = tmp_path / "libLLVM.so"
    library.write_bytes(b"one")
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(library))
    before = variants.machine_key()
    library.write_bytes(b"another build")
    assert variants.machine_key() != before


def test_a_timed_out_probe_is_not_kept(verdicts: Path) -> None:
    probe, calls = counting_probe({"cuda_ad_rgb": None})
    assert variants.cached_probe("cuda_ad_rgb", probe) is False
    assert variants.cached_probe("cuda_ad_rgb", probe) is False
    assert calls == ["cuda_ad_rgb", "cuda_ad_rgb"] and not verdicts.exists()


@pytest.mark.parametrize("content", ["{not json", "[1, 2]", '{"KEY": "not a table"}'])
def test_a_damaged_verdict_file_is_probed_and_rewritten(verdicts: Path, content: str) -> None:
    verdicts.parent.mkdir(parents=True)
    verdicts.write_text(content.replace("KEY", variants.machine_key()))
    probe, calls = counting_probe({"llvm_ad_rgb": True})
    assert variants.cached_probe("llvm_ad_rgb", probe) is True
    assert calls == ["llvm_ad_rgb"]
    assert json.loads(verdicts.read_text()) == {variants.machine_key(): {"llvm_ad_rgb": True}}


def test_an_unwritable_place_only_costs_a_probe(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a file"
    blocker.write_text("")
    monkeypatch.setenv("CRACKLE_VARIANT_CACHE", str(blocker / "variants.json"))  # under a file: cannot be made
    probe, calls = counting_probe({"llvm_ad_rgb": True})
    assert variants.cached_probe("llvm_ad_rgb", probe) is True
    assert variants.cached_probe("llvm_ad_rgb", probe) is True
    assert calls == ["llvm_ad_rgb", "llvm_ad_rgb"]


def test_off_keeps_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CRACKLE_VARIANT_CACHE", "off")
    assert variants.verdict_file() is None
    probe, calls = counting_probe({"llvm_ad_rgb": False})
    assert variants.cached_probe("llvm_ad_rgb", probe) is False
    assert variants.cached_probe("llvm_ad_rgb", probe) is False
    assert calls == ["llvm_ad_rgb", "llvm_ad_rgb"]


def test_the_default_place_is_the_user_cache(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("CRACKLE_VARIANT_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert variants.verdict_file() == tmp_path / "crackle-variants.json"


def test_the_verdicts_leave_the_stage_cache_usable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The default place is beside the stage cache's default folder: a verdict written before the
    first stage entry must not make that folder look like a user's (the cache refuses those)."""
    from pipeline.stages.cache import StageCache, default_cache_root, folder_kind

    monkeypatch.delenv("CRACKLE_VARIANT_CACHE", raising=False)
    monkeypatch.delenv("CRACKLE_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    variants.cached_probe("llvm_ad_rgb", lambda variant: True)
    root = default_cache_root()
    assert not root.exists() or folder_kind(root) in ("empty", "cache")
    StageCache(root).write("mesh", "ab" * 32, 1)
    assert folder_kind(root) == "cache"


def test_choose_variant_uses_the_kept_verdicts(verdicts: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    probed: list[str] = []
    monkeypatch.setattr(variants, "probe_variant", lambda v: probed.append(v) or v == "llvm_ad_rgb")
    assert variants.choose_variant("auto") == "llvm_ad_rgb"
    assert variants.choose_variant("auto") == "llvm_ad_rgb"
    assert probed == ["cuda_ad_rgb", "llvm_ad_rgb"]
    with pytest.raises(variants.RenderError, match="does not work on this machine"):
        variants.choose_variant("scalar_rgb")
