"""Shared helpers: cheap envs and seeded rollouts."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import pbrl_envs  # noqa: E402, F401  (registers the ids)

FAST_TASK = "Reacher"
"""Gymnasium MuJoCo Reacher: 50-step episodes, 25-step segments, ~10k steps/s."""


def rollout(env: gym.Env, steps: int, seed: int | None = 0, action_seed: int = 0) -> list[dict]:
    """Take ``steps`` random steps (resetting at episode ends) and return every step's info."""
    rng = np.random.default_rng(action_seed)
    infos = []
    if seed is not None or env.unwrapped._needs_reset:
        env.reset(seed=seed)
    space = env.action_space
    for _ in range(steps):
        action = rng.uniform(space.low, space.high).astype(np.float32)
        _, _, terminated, truncated, info = env.step(action)
        infos.append(info)
        if terminated or truncated:
            env.reset()
    return infos


HIDE_MODULES = """
import importlib.abc, sys
class Hide(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in {hidden!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, Hide())
"""
"""Prepended to a script so that the top-level modules ``hidden`` cannot be imported in it."""


@pytest.fixture
def python_without():
    """``run(hidden, code, timeout)``: ``code`` in a fresh interpreter where ``hidden`` cannot be imported."""
    import subprocess
    import sys

    def run(hidden: list[str], code: str, timeout: float = 120) -> subprocess.CompletedProcess:
        script = HIDE_MODULES.format(hidden=sorted(hidden)) + code
        return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=timeout)

    return run


@pytest.fixture
def reacher() -> gym.Env:
    """A Reacher env with a mistake teacher, 400 steps (8 episodes) taken."""
    env = gym.make(f"PbRL/{FAST_TASK}-mistake0.3-v0")
    rollout(env, 400)
    yield env
    env.close()


# ------------------------------------------------------------------------------ the slow set (issue 42)
# fmt: off
SLOW = {
    # Fresh virtual environments filled by pip from the package registry.
    "tests/test_install.py::test_env_only_install": "pip installs the project into a new venv, twice",
    "tests/test_install.py::test_the_lock_picks_the_cpu_torch_wheel": "pip resolves the lock in a new venv",
    # Training runs end to end, in subprocesses (each imports torch) or several cells long.
    "tests/rime_agent/test_rime_resume.py::test_resume_after_sigkill_continues_without_charging_feedback_twice":
        "rime-train killed, resumed and compared with a whole run: three 2000-step smoke runs",
    "tests/benchmark/test_runner.py::test_local_sweep_runs_every_cell_and_records_diagnostics":
        "the module's local sweep: rime, PrefSAC and sac cells of 800 steps",
    "tests/benchmark/test_runner.py::test_a_finished_sweep_is_not_rerun_and_may_grow": "the local sweep",
    "tests/benchmark/test_runner.py::test_a_changed_plan_is_refused_in_the_same_folder": "the local sweep",
    "tests/benchmark/test_runner.py::test_surf_rune_and_mrn_run_through_the_runner":
        "three 800-step cells of surf, rune and mrn",
    "tests/benchmark/test_runner.py::test_ray_backend_on_a_real_local_ray_instance": "starts a Ray instance",
    "tests/benchmark/test_reward_track.py::test_the_ray_backend_runs_reward_cells_as_the_local_one_does":
        "starts a Ray instance",
    "tests/benchmark/test_heldout.py::test_every_session_and_the_end_are_measured_on_1000_pairs":
        "the module's two 800-step rime cells",
    "tests/benchmark/test_heldout.py::test_the_measurement_changes_nothing_the_algorithm_sees": "rime cells",
    "tests/benchmark/test_heldout.py::test_an_algorithm_without_a_reward_is_recorded_as_none": "rime cells",
    "tests/benchmark/test_heldout.py::test_old_records_without_the_field_load": "the rime cells",
    "tests/benchmark/test_heldout.py::test_a_record_with_bad_heldout_rows_is_invalid_naming_the_row":
        "the rime cells",
    "tests/benchmark/test_cell_resume.py::test_a_killed_cell_continues_from_its_checkpoint":
        "a whole cell, a killed one and its resume, per algorithm",
    "tests/benchmark/test_cell_resume.py::test_another_runs_checkpoint_is_refused":
        "a killed cell (subprocess) and a whole 800-step cell",
    "tests/benchmark/test_cell_resume.py::test_a_damaged_checkpoint_is_refused":
        "a killed cell (subprocess) and a whole 800-step cell",
    "tests/benchmark/test_pinned_queue.py::test_a_commit_line_runs_from_its_own_clone":
        "git clones and three sac cells through pbrl-bench",
    "tests/benchmark/test_pinned_queue.py::test_a_relative_pinned_dir_still_runs_the_pins_code":
        "a git clone and a sac cell through pbrl-bench",
    "tests/benchmark/test_pinned_queue.py::test_at_a_pin_whose_runner_cannot_resume":
        "git clones and a sac cell through pbrl-bench",
    "tests/benchmark/test_pinned_queue.py::test_a_clone_whose_run_rewrote_its_committed_sweep_json":
        "git clones and a sac cell through pbrl-bench, queued four times",
    "tests/human/test_human_teacher.py::test_rime_train_learns_from_people_answering":
        "a 1000-step Hopper run that renders every queried clip",
    "tests/rime_agent/test_rime_smoke.py::test_smoke_preset_writes_the_whole_run_directory":
        "the whole 2000-step smoke preset",
    "tests/rime_agent/test_rime_smoke.py::test_seed_zero_stays_zero_and_runs_repeat": "three runs",
    "tests/benchmark/test_reward_saturation.py::test_the_replay_of_a_cell_trains_the_cell_again":
        "a run, then two replays of its reward training",
    "tests/test_cli.py::test_rime_train_prints_a_line_per_session": "a rime-train run in a subprocess",
    "tests/benchmark/test_runner.py::test_resume_after_the_sweep_is_killed":
        "pbrl-bench killed and rerun: two CLI processes and seven cell processes",
    "tests/benchmark/test_input_errors.py::test_an_invalid_record_is_listed_by_status_rerun":
        "a sweep of four cells and its rerun of three: seven cell processes",
    "tests/benchmark/test_runner.py::test_a_rerun_cell_starts_from_an_empty_work_folder":
        "an 800-step rime cell",
    "tests/rime_agent/test_rime_official.py::test_a_run_warm_started_officially_resumes_exactly":
        "a whole run, a cut one and its resume",
    "tests/rime_agent/test_rime_official.py::test_the_guard_s_resets_reach_the_session_table": "two runs",
}
# fmt: on
"""Tests kept out of ``make test`` (``-m "not slow"``, pyproject.toml) and run by ``make test-all``: each
node id (a prefix of it: every parameter) with why it is slow. Marked here, in one place, so that the
list is reviewed as a whole; a name that matches no collected test of a collected file is an error."""


def _slow_reason(nodeid: str) -> str | None:
    return next((why for prefix, why in SLOW.items() if nodeid.startswith(prefix)), None)


def _shared_fixture_group(item: pytest.Item) -> str | None:
    """The xdist group of a test using a module- or session-scoped fixture of this suite, else ``None``.

    Such tests run on one worker (``--dist loadgroup``), so that the fixture is set up once, not once per
    worker that happens to draw one of its tests.
    """
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return None
    for name in info.names_closure:
        for fixturedef in info.name2fixturedefs.get(name, ()):
            if fixturedef.scope not in ("module", "session", "package"):
                continue
            module = getattr(fixturedef.func, "__module__", "") or ""
            if module.startswith(("_pytest", "pytest", "xdist")):
                continue
            return item.nodeid.split("::")[0] if fixturedef.scope == "module" else name
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    files = {item.nodeid.split("::")[0] for item in items}
    used = set()
    for item in items:
        reason = _slow_reason(item.nodeid)
        if reason is not None:
            item.add_marker(pytest.mark.slow(reason=reason))
            used.update(prefix for prefix in SLOW if item.nodeid.startswith(prefix))
        group = _shared_fixture_group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
    stale = [prefix for prefix in SLOW if prefix.split("::")[0] in files and prefix not in used]
    if stale:
        raise pytest.UsageError(f"tests/conftest.py SLOW names no collected test: {stale}")
