"""The README is a user guide whose commands and snippets work as written.

``tests/test_data_safety.py`` runs the posterior snippet verbatim and the trainer snippet at 2 gradient steps; here
the transfer snippet runs verbatim, every ``sb3-mo2`` command of the README parses with the real parser, and the
README stays short, links only to files that exist and says on how many cores its timings were measured.
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from sb3_mo2.cli import build_parser

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def blocks(language: str) -> list[str]:
    return [block.split("\n", 1)[1] for block in README.split("```")[1::2] if block.startswith(language + "\n")]


def commands() -> list[str]:
    """Every command line of the README's bash blocks (comments dropped, ``a && b`` split)."""
    lines = [line.split("  #")[0].strip() for block in blocks("bash") for line in block.splitlines()]
    return [part.strip() for line in lines if line for part in line.split("&&")]


def test_readme_is_a_short_user_guide():
    assert len(README.splitlines()) <= 150
    for phrase in ("on our machines", "reference machine", "../shared", "shared/", "p~T", "O_pred", "pi^C"):
        assert phrase not in README, phrase
    headings = re.findall(r"^## (.+)$", README, flags=re.MULTILINE)
    assert headings[:2] == ["Run it", "Test it"] and headings[-1] == "Where to read more"


def test_readme_links_point_at_files_of_the_repository():
    targets = re.findall(r"\]\(([^)#]+)\)", README)
    local = [t for t in targets if not t.startswith("http")]
    assert {"docs/cli.md", "docs/research_notes.md", "benchmarks/RESULTS.md"} <= set(local)
    for target in local:
        assert (REPO / target).is_file(), target
    for doc in (REPO / "docs").glob("*.md"):
        for target in re.findall(r"\]\(([^)#]+)\)", doc.read_text()):
            if not target.startswith("http"):
                assert (doc.parent / target).resolve().is_file(), f"{doc.name}: {target}"


def test_readme_timings_say_on_how_many_cores():
    for line in README.splitlines():
        if re.search(r"\d\s*(min|minutes|s)\b", line):
            assert "core" in line, line


def test_every_sb3_mo2_command_of_the_readme_parses():
    parser = build_parser()
    found = [c for c in commands() if c.startswith("sb3-mo2 ")]
    assert {shlex.split(c)[1] for c in found} == {"quickstart", "collect", "train-options", "evaluate-options", "sweep"}
    for command in found:
        parser.parse_args(shlex.split(command)[1:])  # SystemExit (a failed test) on a flag that does not exist


def test_the_readme_installs_only_extras_that_exist():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    extras = set(tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"])
    for command in commands():
        for listed in re.findall(r'pip install -e "\.\[([\w,]+)\]"', command):
            assert set(listed.split(",")) <= extras, command


def test_the_zoo_command_names_registered_envs():
    import gymnasium as gym

    import sb3_mo2  # noqa: F401  (registers the transfer mazes)

    zoo = [shlex.split(c) for c in commands() if c.startswith("python -m sb3_mo2.zoo ")]
    assert zoo
    for argv in zoo:
        gym.spec(argv[argv.index("--env") + 1])


@pytest.mark.slow
def test_readme_transfer_snippet_runs_as_written_and_succeeds(monkeypatch, tmp_path):
    (block,) = [b for b in blocks("python") if "OptionEnv(" in b and "MPO(" in b]
    monkeypatch.chdir(tmp_path)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(block, {"__name__": "readme"})
    match = re.search(r"greedy success: (\d+) of 10", printed.getvalue())
    assert match, printed.getvalue()[-2000:]
    assert int(match.group(1)) >= 8
    assert "rollout/" not in printed.getvalue()  # verbose=0: no log tables


def test_readme_installs_the_cpu_torch_first():
    first = blocks("bash")[0].splitlines()
    assert first[0].startswith('pip install "torch==') and first[1].startswith("pip install -e . && sb3-mo2 quickstart")
    assert "download.pytorch.org/whl/cpu" in (REPO / "README.md").read_text()


def test_readme_points_only_at_files_a_user_has():
    import re

    text = (REPO / "README.md").read_text()
    assert "shared/" not in text and "DESIGN.md" not in text
    for target in re.findall(r"\]\(((?:docs|zoo_configs|sb3_mo2)/[^)#]+)\)", text):
        assert (REPO / target).is_file(), target
    for doc in (REPO / "docs").glob("*.md"):
        assert "shared/" not in doc.read_text() and "DESIGN.md" not in doc.read_text(), doc


def test_readme_posterior_snippet_runs_as_written():
    (block,) = [b for b in blocks("python") if "hindsight_option_posterior(" in b]
    namespace: dict = {}
    exec(block, namespace)
    out = namespace["out"]
    assert out.log_prior.shape == (8, 100, 4) and out.log_likelihood.shape == (8, 100) and out.init_prob.shape == (8, 100)


def test_readme_trainer_snippet_is_the_cpu_setting_and_runs(pointmaze_dataset_id, tmp_path, monkeypatch):
    (block,) = [b for b in blocks("python") if "MO2(" in b and "learn(" in b]
    assert 'trainer_settings("options_pointmaze_cpu")' in block and "total_steps=4000" in block  # read by name
    monkeypatch.chdir(tmp_path)
    block = block.replace("sb3_mo2/pointmaze-large-v0", pointmaze_dataset_id).replace("total_steps=4000", "total_steps=2")
    exec(block.replace("progress_bar=True", "progress_bar=False"), {})
    from sb3_mo2 import OfflineOptionTrainer, OptionPolicy

    assert OptionPolicy.load(tmp_path / "pointmaze_options.pt").metadata["num_steps"] == 2
    assert OfflineOptionTrainer.resume(tmp_path / "pointmaze_options_trainer.pt").num_steps == 2
