"""Installing into an existing environment: the core alone, the extras, the missing-extra errors, the lock.

The fast tests hide a suite from a fresh interpreter with an import hook, exactly as if it were not
installed. ``test_env_only_install`` does the real thing: ``pip install -e .`` into a new venv (from the
package registry, at the lock's versions), then the ``[mujoco]`` extra alone (MuJoCo and imageio).
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import textwrap
import venv

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LOCK = ROOT / "constraints.txt"

HIDE = """
import importlib.abc, sys
HIDDEN = set({hidden!r})
class Hide(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in HIDDEN:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Hide())
"""


def run_hidden(hidden: list[str], code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter in which the modules ``hidden`` cannot be imported."""
    script = HIDE.format(hidden=hidden) + textwrap.dedent(code)
    return subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=ROOT,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )  # fmt: skip


MAKE_AND_REPORT = """
import gymnasium as gym, pbrl_envs
from pbrl_envs.extras import MissingExtra
try:
    gym.make({env_id!r})
except MissingExtra as error:
    assert isinstance(error, gym.error.DependencyNotInstalled) and isinstance(error, ImportError)
    print("MISSING", error.extra, "|", error)
else:
    print("MADE")
"""


@pytest.mark.parametrize(
    ("env_id", "hidden", "extra"),
    [
        ("PbRL/Walker-walk-mistake0.3-v0", ["dm_control"], "dmc"),
        ("PbRL/Walker-walk-oracle-v0", ["shimmy"], "dmc"),
        ("PbRL/Hammer-mistake0.2-v0", ["metaworld"], "metaworld"),
        ("PbRL/FetchPushDense-oracle-v0", ["gymnasium_robotics"], "robotics"),
        ("PbRL/Reacher-oracle-v0", ["mujoco"], "mujoco"),
        ("PbRL/Walker-walk-oracle-v0", ["dm_env"], "dmc"),  # a dependency of the suite, deep inside it
    ],
)
def test_a_task_whose_suite_is_missing_names_the_extra(env_id, hidden, extra):
    result = run_hidden(hidden, MAKE_AND_REPORT.format(env_id=env_id))
    assert result.returncode == 0, result.stderr
    line = result.stdout.strip().splitlines()[-1]
    assert line.startswith(f"MISSING {extra} |"), line
    assert f"pip install 'pbrl-envs[{extra}]'" in line
    assert repr(hidden[0]) in line  # and which module is missing


def test_the_other_suites_work_while_one_is_missing():
    result = run_hidden(["dm_control", "metaworld"], MAKE_AND_REPORT.format(env_id="PbRL/Reacher-oracle-v0"))
    assert result.stdout.strip() == "MADE", result.stderr


def test_rime_agent_without_the_agent_extra_names_it():
    for hidden in (["torch"], ["stable_baselines3"]):
        result = run_hidden(hidden, "import rime_agent")
        assert result.returncode != 0
        last = result.stderr.strip().splitlines()[-1]
        assert "rime_agent needs the [agent] extra: pip install 'pbrl-envs[agent]'" in last, last
        assert repr(hidden[0]) in last


def script(function: str, argv: list[str]) -> str:
    """Code that runs ``pbrl_envs.scripts.function`` (a console script as pip installs it) on ``argv``."""
    argv = [function.replace("_", "-"), *argv]
    return f"import sys; sys.argv = {argv!r}; from pbrl_envs import scripts; sys.exit(scripts.{function}())"


def sweep_to_report(tmp: pathlib.Path) -> pathlib.Path:
    """A copy of a committed sweep's definition and records (a report of it draws figures)."""
    source = ROOT / "benchmarks/results/sweep_metaworld_sac_ceiling_cpu"
    for path in [source / "sweep.json", *source.glob("cells/*/record.json")]:
        (tmp / path.relative_to(source)).parent.mkdir(parents=True, exist_ok=True)
        (tmp / path.relative_to(source)).write_bytes(path.read_bytes())
    return tmp


RUN = "run --envs PbRL/Reacher-oracle-v0 --seeds 0 --out {tmp}/out --quiet"
REWARD_RUN = "reward run --learners pebble --tasks Reacher --teachers oracle --seeds 0 --out {tmp}/out"
GENERATE = "generate --num-pairs 5 --episodes 1 --out {tmp}/gen"


@pytest.mark.parametrize(
    ("hidden", "function", "argv", "extra"),
    [
        ("torch", "rime_train", "--version", "agent"),
        ("stable_baselines3", "rime_train", "--env PbRL/Reacher-oracle-v0", "agent"),
        ("dm_control", "rime_train", "--env PbRL/Walker-walk-oracle-v0 --run-dir {tmp}/run", "dmc"),
        ("torch", "pbrl_bench", f"{RUN} --algos rime", "agent"),
        ("torch", "pbrl_bench", REWARD_RUN, "agent"),
        ("ray", "pbrl_bench", f"{RUN} --algos sac --backend ray", "ray"),
        ("matplotlib", "pbrl_bench", "report {report}", "bench"),
        ("uvicorn", "pbrl_label", "serve --dir {tmp}/labels", "human"),
        ("starlette", "pbrl_label", "serve --dir {tmp}/labels", "human"),
        ("minari", "pbrl_envs", f"{GENERATE} --task Reacher", "minari"),
        ("dm_control", "pbrl_envs", f"{GENERATE} --task Walker-walk", "dmc"),
    ],
)
def test_a_console_script_without_an_extra_says_so_in_one_line(hidden, function, argv, extra, tmp_path):
    report = sweep_to_report(tmp_path / "report") if "{report}" in argv else ""
    result = run_hidden([hidden], script(function, argv.format(tmp=tmp_path, report=report).split()))
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    named = f"needs the [{extra}] extra: pip install 'pbrl-envs[{extra}]' (missing module {hidden!r})"
    assert lines[0].startswith(f"{function.replace('_', '-')}: error: ") and named in lines[0], lines[0]


HUMAN_ENV = "import gymnasium as gym, pbrl_envs; gym.make('PbRL/Reacher-human-v0', human={'label_dir': 'T'})"


@pytest.mark.parametrize(
    ("hidden", "code", "extra"),
    [
        ("stable_baselines3", "from pbrl_envs.wrappers import LearnedRewardVecEnv", "agent"),
        ("torch", "import pbrl_envs.wrappers.vec_reward", "agent"),
        ("torch", "import pbrl_envs.benchmark.sac", "agent"),
        ("starlette", "import pbrl_envs.human.app", "human"),
        ("uvicorn", "import pbrl_envs.human.server", "human"),
        ("PIL", HUMAN_ENV, "human"),
        ("crowdkit", "import pbrl_envs; pbrl_envs.aggregate_labels([0], ['a'], [1.0])", "crowd"),
    ],
)
def test_an_import_or_make_without_an_extra_raises_missing_extra_naming_it(hidden, code, extra, tmp_path):
    result = run_hidden([hidden], code.replace("'T'", repr(str(tmp_path / "labels"))))
    last = result.stderr.strip().splitlines()[-1]
    assert result.returncode == 1 and last.startswith("pbrl_envs.extras.MissingExtra: "), result.stderr
    assert f"needs the [{extra}] extra: pip install 'pbrl-envs[{extra}]' (missing module {hidden!r})" in last


def test_the_console_scripts_are_the_ones_that_name_a_missing_extra():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {name: f"pbrl_envs.scripts:{name.replace('-', '_')}" for name in scripts}
    assert set(scripts) == {"pbrl-envs", "rime-train", "pbrl-bench", "pbrl-label"}


def test_importing_pbrl_envs_needs_no_extra():
    hidden = ["mujoco", "dm_control", "metaworld", "gymnasium_robotics", "torch", "matplotlib", "PIL", "tqdm"]
    result = run_hidden(
        hidden, "import pbrl_envs, pbrl_envs.human, pbrl_envs.datasets; print(len(pbrl_envs.tasks()))"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "117"


def test_py_typed_ships_with_both_packages():
    from importlib.metadata import files

    shipped = {str(f) for f in files("pbrl-envs") or []}
    text = (ROOT / "pyproject.toml").read_text()
    assert '"pbrl_envs" = ["py.typed"]' in text and '"rime_agent" = ["py.typed"]' in text
    assert (ROOT / "pbrl_envs" / "py.typed").is_file() and (ROOT / "rime_agent" / "py.typed").is_file()
    assert shipped  # the distribution is installed (editable), so its metadata lists its files


def test_the_extras_and_their_modules_agree_with_pyproject():
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib
    from pbrl_envs.extras import EXTRAS, SUITE_EXTRAS

    optional = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert set(EXTRAS) <= set(optional)
    assert set(SUITE_EXTRAS.values()) <= set(EXTRAS)
    everything = optional["all"][0]
    for extra in set(EXTRAS) - {"ray"}:  # [all] is every extra but [ray], which only a cluster needs
        assert extra in everything, f"[all] lacks [{extra}]"
    core = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert [d.split(">")[0] for d in core] == ["numpy", "gymnasium"]


def test_pytest_says_why_a_test_was_skipped(tmp_path):
    """``make test`` without chromium skips the browser tests: the summary gives the reason, not a count."""
    (tmp_path / "test_skips.py").write_text(
        "import pytest\n\n\ndef test_needs_a_browser():\n    pytest.skip('no /usr/bin/chromium here')\n"
    )
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-c", str(ROOT / "pyproject.toml"), "--rootdir", str(tmp_path),
         "-p", "no:cacheprovider", str(tmp_path / "test_skips.py")],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stdout + result.stderr
    assert "SKIPPED [1] test_skips.py:5: no /usr/bin/chromium here" in result.stdout, result.stdout


def _pip_report(python: pathlib.Path, *args: str, tmp: pathlib.Path) -> list[tuple[str, str]]:
    report = tmp / "report.json"
    subprocess.run(
        [str(python), "-m", "pip", "install", "--dry-run", "--quiet", "--report", str(report), *args],
        check=True, cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    return [
        (i["metadata"]["name"].lower(), i["metadata"]["version"])
        for i in json.loads(report.read_text())["install"]
    ]


def _fresh_venv(path: pathlib.Path) -> pathlib.Path:
    venv.EnvBuilder(with_pip=True).create(path)
    return path / "bin" / "python"


def test_the_lock_picks_the_cpu_torch_wheel(tmp_path):
    python = _fresh_venv(tmp_path / "venv")
    picked = dict(_pip_report(python, "-c", str(LOCK), ".[agent]", tmp=tmp_path))
    assert picked["torch"] == "2.13.0+cpu"
    cuda = sorted(name for name in picked if name.startswith(("nvidia-", "triton", "cuda")))
    assert not cuda, f"the lock lets pip pull CUDA packages: {cuda}"


ENV_ONLY = """
import importlib.util, gymnasium as gym, numpy as np, pbrl_envs
from pbrl_envs.extras import MissingExtra
absent = [m for m in ("torch", "stable_baselines3", "dm_control", "metaworld", "matplotlib", "minari",
                      "crowdkit") if importlib.util.find_spec(m) is not None]
assert not absent, absent
try:
    gym.make("PbRL/Walker-walk-mistake0.3-v0")
except MissingExtra as error:
    print("DMC:", error)
try:
    import rime_agent
except MissingExtra as error:
    print("AGENT:", error)
try:
    pbrl_envs.aggregate_labels([0, 0], ["a", "b"], [1.0, 1.0])
except MissingExtra as error:
    print("CROWD:", error)
if importlib.util.find_spec("mujoco") is not None:
    env = gym.make("PbRL/Reacher-mistake0.3-v0")
    env.reset(seed=0)
    for _ in range(100):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    feedback = env.unwrapped.query([0, 50], [25, 75])
    print("REACHER:", feedback.labels.dtype, len(feedback), env.unwrapped.feedback_left)
"""


def test_env_only_install(tmp_path):
    """``pip install -e .`` into a fresh venv, no extras: the env family works, the extras are named."""
    python = _fresh_venv(tmp_path / "venv")
    pip = [str(python), "-m", "pip", "install", "--quiet", "-c", str(LOCK)]
    subprocess.run([*pip, "-e", str(ROOT)], check=True, capture_output=True, text=True, timeout=600)
    env = {**os.environ, "MUJOCO_GL": "egl"}
    run = [str(python), "-c", ENV_ONLY]
    core = subprocess.run(run, capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert core.returncode == 0, core.stderr
    assert "DMC: task Walker-walk (a dm_control task) needs the [dmc] extra" in core.stdout
    assert "AGENT: rime_agent needs the [agent] extra: pip install 'pbrl-envs[agent]'" in core.stdout
    crowd = "CROWD: aggregating a crowd's labels needs the [crowd] extra: pip install 'pbrl-envs[crowd]'"
    assert crowd in core.stdout
    assert "REACHER" not in core.stdout
    # The console scripts pip wrote: one line naming the extra, no traceback.
    bin_dir, report = python.parent, sweep_to_report(tmp_path / "report")
    generate = ["pbrl-envs", *GENERATE.format(tmp=tmp_path).split(), "--task", "Reacher"]
    for argv, extra in [
        (["rime-train", "--version"], "agent"),
        (["pbrl-label", "serve", "--dir", str(tmp_path / "labels")], "human"),
        (["pbrl-bench", "report", str(report)], "bench"),
        (generate, "mujoco"),
    ]:
        line = one_line(bin_dir, argv, tmp_path)
        assert f"needs the [{extra}] extra: pip install 'pbrl-envs[{extra}]'" in line, line
    vec = subprocess.run([str(python), "-c", "from pbrl_envs.wrappers import LearnedRewardVecEnv"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)  # fmt: skip
    assert "pbrl_envs.wrappers.LearnedRewardVecEnv needs the [agent] extra" in vec.stderr.splitlines()[-1]

    subprocess.run([*pip, "-e", f"{ROOT}[mujoco]"], check=True, capture_output=True, text=True, timeout=600)
    with_mujoco = subprocess.run(run, capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert with_mujoco.returncode == 0, with_mujoco.stderr
    assert "REACHER: float32 2 998" in with_mujoco.stdout
    assert "DMC: task Walker-walk" in with_mujoco.stdout
    line = one_line(bin_dir, generate, tmp_path)
    assert "needs the [minari] extra: pip install 'pbrl-envs[minari]'" in line, line


def one_line(bin_dir: pathlib.Path, argv: list[str], cwd: pathlib.Path) -> str:
    """The one line a console script of ``bin_dir`` prints to stderr, exiting with status 2."""
    result = subprocess.run(
        [str(bin_dir / argv[0]), *argv[1:]], capture_output=True, text=True, timeout=300, cwd=cwd,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )  # fmt: skip
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith(f"{argv[0]}: error: "), (
        argv, result.stderr,
    )  # fmt: skip
    return lines[0]
