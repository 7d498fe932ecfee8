"""The RIME paper's per-cell results (Cheng et al., ICML 2024), for reports to put next to ours.

:func:`paper_result` has the cells the paper reports for one task and one teacher; :func:`paper_average`
has its main table, which averages each algorithm over the five error rates of a task (10 runs each), the
only place SURF, RUNE and MRN appear. Scale of the paper's runs: SAC 2x1024 (DMControl) / 3x256 (Meta-World),
batch 1024 / 512, 1M env steps (500k for Walker and Cheetah in the official configs), the feedback of its
"feedback amount" table; the run counts are given per table.

Example:
    >>> from pbrl_envs.benchmark.paper import paper_result
    >>> paper_result("rime", "Walker-walk", "mistake0.3")
    PaperResult(mean=741.0, std=139.0, runs=5, table='the component-analysis table', labels=None)
    >>> surf = paper_average("surf", "Walker-walk")
    >>> surf.mean, surf.std, surf.runs, surf.table
    (211.28, 195.25, 10, 'the main table (mean over 5 error rates)')
    >>> paper_result("pebble", "Hammer", "mistake0.2").labels  # the trade-off table's 20,000, half the budget
    20000
    >>> TAU_LOWER_CONVERGED["Walker-walk"]
    0.972
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperResult:
    """One reported cell: mean and std of the final metric over ``runs`` runs, and where it is printed.

    ``labels`` is the feedback the paper's runs used where the table states it (its trade-off tables),
    else ``None`` (the feedback-amount table's budget for the task and error rate).
    """

    mean: float
    std: float
    runs: int
    table: str
    labels: int | None = None


_COMPONENTS = "the component-analysis table"
_ROBUST = "the robust-training-methods table"
_TEACHERS = "the other-teachers table"

_TABLE: dict[tuple[str, str, str], PaperResult] = {}


def _add(
    table: str,
    runs: int,
    task: str,
    teacher: str,
    rows: dict[str, tuple[float, float]],
    labels: int | None = None,
) -> None:
    for algo, (mean, std) in rows.items():
        _TABLE[(algo, task, teacher)] = PaperResult(float(mean), float(std), runs, table, labels)


# Component analysis: WS / tau_lower / tau_upper switches, 5 runs.
for _task, _eps, _values in (
    ("Walker-walk", "0.1", (749, 123, 821, 93, 688, 148, 886, 70, 842, 107, 909, 132)),
    ("Walker-walk", "0.3", (431, 157, 483, 144, 457, 190, 492, 188, 693, 167, 741, 139)),
    ("Button-press", "0.1", (93.1, 10.6, 92.7, 11.8, 97.2, 4.6, 89.8, 11.5, 96.9, 4.0, 99.9, 0.3)),
    ("Button-press", "0.3", (22.0, 13.8, 25.8, 16.2, 64.7, 26.5, 35.1, 24.1, 51.4, 30.0, 80.0, 27.7)),
):
    _names = ("pebble", "rime-ws-only", "rime-no-ws", "rime-no-lower", "rime-no-upper", "rime")
    _add(
        _COMPONENTS, 5, _task, f"mistake{_eps}", {n: _values[2 * i : 2 * i + 2] for i, n in enumerate(_names)}
    )

# Robust training methods at mistake 0.3 (runs not stated; the paper's default is 5).
for _task, _values in (
    ("Walker-walk", (572, 247, 453, 295, 548, 240, 425, 172)),
    ("Quadruped-walk", (295, 194, 246, 22, 234, 47, 117, 32)),
    ("Button-press", (74.1, 20.9, 71.2, 31.0, 36.0, 35.2, 27.8, 21.0)),
    ("Hammer", (37.6, 26.1, 17.8, 26.9, 20.2, 31.4, 4.2, 2.3)),
):
    _names = ("pebble-adt", "pebble-mae", "pebble-tce", "pebble-ls")
    _add(_ROBUST, 5, _task, "mistake0.3", {n: _values[2 * i : 2 * i + 2] for i, n in enumerate(_names)})
_add(_ROBUST, 5, "Quadruped-walk", "mistake0.3", {"pebble": (125, 38), "rime": (301, 184)})
_add(_ROBUST, 5, "Hammer", "mistake0.3", {"pebble": (8.6, 4.8), "rime": (58.5, 42.0)})

# The trade-off tables (RIME's in the ablation section, PEBBLE's in the appendix), 5 runs, at a stated
# feedback volume: N, the feedback-amount table's smaller budget, and 2N, its budget for error rates >= 0.2.
# They fill the cells no other table has. Where they repeat one (Walker and Button-press at 0.3, 2N), the
# numbers agree. One does not: the robust-methods table's PEBBLE on Quadruped at 0.3 (125 +- 38) is the
# trade-off tables' N number (2000 labels), while its RIME (301 +- 184) is the 2N one; the protocol's budget
# there is 4000 (2N), so PEBBLE's 2N number (165 +- 35) is the one set next to ours.
_VOLUME = "the feedback-volume trade-off table"
_ERROR = "the error-rate trade-off table"
for _table, _task, _eps, _labels, _rime, _pebble in (
    (_VOLUME, "Walker-walk", "0.2", 1000, (894, 80), (656, 158)),
    (_VOLUME, "Quadruped-walk", "0.2", 4000, (477, 152), (212, 47)),
    (_VOLUME, "Quadruped-walk", "0.3", 4000, (301, 184), (165, 35)),
    (_VOLUME, "Button-press", "0.2", 20000, (93.4, 13.6), (26.2, 35.7)),
    (_ERROR, "Quadruped-walk", "0.1", 2000, (484, 166), (292, 166)),
    (_ERROR, "Hammer", "0.1", 20000, (46.5, 43.9), (36.6, 41.4)),
    (_ERROR, "Hammer", "0.2", 20000, (41.2, 48.0), (20.0, 17.8)),  # half the protocol's 40000: none at 40000
):
    _add(_table, 5, _task, f"mistake{_eps}", {"rime": _rime, "pebble": _pebble}, _labels)

# Other teachers, 5 runs: (oracle, equal, skip, myopic) per algorithm. The paper's myopic gamma is 0.9.
for _task, _rows in (
    ("Walker-walk", {"pebble": (877.44, 44.06, 930.90, 17.77, 904.31, 26.59, 762.53, 165.98),
                     "rime": (958.87, 3.08, 954.89, 1.43, 950.83, 16.44, 952.16, 1.80)}),
    ("Quadruped-walk", {"pebble": (620.35, 193.74, 743.04, 107.30, 776.01, 65.86, 622.78, 200.04),
                        "rime": (678.36, 33.02, 784.05, 56.96, 755.58, 116.24, 688.44, 130.59)}),
    ("Button-press", {"pebble": (100.0, 0.0, 100.0, 0.0, 100.0, 0.0, 99.8, 0.4),
                      "rime": (100.0, 0.0, 100.0, 0.0, 100.0, 0.0, 100.0, 0.0)}),
    ("Hammer", {"pebble": (37.46, 44.95, 53.20, 34.20, 55.40, 33.97, 48.40, 40.39),
                "rime": (56.00, 27.28, 53.80, 36.17, 54.80, 34.25, 70.60, 38.95)}),
):  # fmt: skip
    for _algo, _v in _rows.items():
        for _i, _teacher in enumerate(("oracle", "equal0.1", "skip0.1", "myopic0.9")):
            _add(_TEACHERS, 5, _task, _teacher, {_algo: (_v[2 * _i], _v[2 * _i + 1])})


def paper_result(algo: str, task: str, teacher: str) -> PaperResult | None:
    """The paper's result for ``algo`` (a rime_agent name) on ``task`` with ``teacher``, or ``None``."""
    return _TABLE.get((algo, task, teacher))


_MAIN = "the main table (mean over 5 error rates)"
_AVERAGES: dict[tuple[str, str], PaperResult] = {}
_MAIN_TASKS = ("Walker-walk", "Cheetah-run", "Quadruped-walk", "Button-press", "Sweep-into", "Hammer")
MAIN_TABLE_ERROR_RATES = (0.1, 0.15, 0.2, 0.25, 0.3)
"""The error rates the main table averages over (its learning-curve figures' columns)."""

for _algo, _v in (
    ("pebble", (692.05, 192.67, 604.77, 126.63, 208.66, 106.81, 50.07, 29.53, 19.09, 29.82, 26.22, 32.08)),
    ("surf", (211.28, 195.25, 341.43, 178.10, 125.51, 40.15, 42.60, 27.55, 16.04, 22.86, 11.43, 22.76)),
    ("rune", (584.06, 271.84, 424.17, 205.16, 152.66, 131.43, 27.04, 18.89, 15.02, 19.18, 12.14, 19.30)),
    ("mrn", (537.40, 281.36, 538.74, 169.63, 139.65, 88.24, 43.48, 30.58, 14.74, 22.89, 6.35, 9.55)),
    ("rime", (837.79, 133.49, 602.18, 96.10, 415.52, 180.74, 85.70, 22.92, 51.96, 42.90, 42.28, 42.31)),
):
    for _i, _task in enumerate(
        ("Walker-walk", "Cheetah-run", "Quadruped-walk", "Button-press", "Sweep-into", "Hammer")
    ):
        _AVERAGES[(_algo, _task)] = PaperResult(_v[2 * _i], _v[2 * _i + 1], 10, _MAIN)


def paper_average(algo: str, task: str) -> PaperResult | None:
    """The main table's result (mean over the mistake teacher's five error rates) or ``None``."""
    return _AVERAGES.get((algo, task))


TAU_LOWER_CONVERGED: dict[str, float] = {"Walker-walk": 0.972, "Button-press": 0.711}
"""The convergence value of RIME's tau_lower per task, from the paper's fixed-lower-bound comparison
(appendix: "the convergence value of tau_lower in RIME are 0.972 and 0.711 for Walker and Button-press")."""
