"""Every Python block of README.md and rime_agent/README.md runs as written (in a fresh folder).

One block is run as a fast variant: the rime_agent block's agent trains the ``smoke`` preset on Walker
(about 30 s), which the test shortens to 600 steps; everything else in it runs unchanged.
"""

from __future__ import annotations

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
READMES = [ROOT / "README.md", ROOT / "rime_agent" / "README.md"]
README_TEXT = READMES[0].read_text()
FAST_VARIANTS = {
    'RIMEConfig.preset("smoke")': 'RIMEConfig.preset("smoke").override({"run.total_steps": 600, '
    '"feedback.every": 100, "feedback.total": 20, "run.eval_every": 300, "run.threads": 1})',
}
"""Text replaced in a block before it runs, to keep the suite fast; each must occur in some block."""

BLOCKS = [
    (readme, i, block)
    for readme in READMES
    for i, block in enumerate(re.findall(r"```python\n(.*?)```", readme.read_text(), flags=re.S))
]


def test_readmes_have_runnable_examples():
    assert sum(r == READMES[0] for r, _, _ in BLOCKS) >= 5 and sum(r == READMES[1] for r, _, _ in BLOCKS) >= 1
    used = [old for old in FAST_VARIANTS if any(old in block for _, _, block in BLOCKS)]
    assert used == list(FAST_VARIANTS)


@pytest.mark.parametrize(
    ("readme", "index", "block"), BLOCKS, ids=[f"{r.parent.name}-{r.name}-block{i}" for r, i, _ in BLOCKS]
)
def test_readme_example_runs(readme, index, block, tmp_path, monkeypatch, capsys):
    assert not re.search(r"^\s*\.\.\.\s*$", block, flags=re.M), "a placeholder line: the block cannot run"
    for old, new in FAST_VARIANTS.items():
        block = block.replace(old, new)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    try:
        exec(compile(block, f"{readme}:block{index}", "exec"), {"__name__": "readme"})
    finally:
        import os

        os.environ.pop("MINARI_DATASETS_PATH", None)
    assert capsys.readouterr().out.strip()


def layout_block() -> str:
    """The code block of README.md's Layout section."""
    section = README_TEXT.split("\n## Layout\n", 1)[1]
    return re.search(r"```\n(.*?)```", section, flags=re.S).group(1)



def test_the_layout_names_every_module_of_pbrl_envs_and_only_files_that_exist():
    block = layout_block()
    entries = re.findall(r"^  (\S+)", block, flags=re.M)  # the pbrl_envs/ entries, indented two spaces
    for entry in entries:
        assert (ROOT / "pbrl_envs" / entry).exists(), f"the Layout names pbrl_envs/{entry}: no such path"
    package = ROOT / "pbrl_envs"
    modules = {p.name for p in package.glob("*.py") if p.name != "__init__.py"}
    folders = {f"{p.name}/" for p in package.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert sorted((modules | folders) - set(entries)) == [], "pbrl_envs/ entries the Layout leaves out"
    every_file = {p.name for p in ROOT.rglob("*.py") if ".venv" not in p.parts}
    named = set(re.findall(r"([\w]+\.py)\b", block))
    assert sorted(named - every_file) == [], "the Layout names files that exist nowhere in the repository"
    examples = {p.name for p in (ROOT / "examples").glob("*.py")}
    assert sorted(examples - named) == [], "examples the Layout leaves out"


def test_the_readme_states_no_count_of_tests_that_would_go_stale():
    counts = re.findall(r"\b\d[\d,]* (?:tests|passed)\b", README_TEXT)
    assert counts == [], f"a hard-coded test count in README.md: {counts}"
