"""Score the scripted baselines on a scenario over several seeds.

Command line::

    python -m baselines.evaluate --scenario paper-fig1 --controllers lloyd,pcenter,random \\
        --n-agents 8 --seeds 10

runs every controller on seeds 0..seeds-1 (the same seeds, hence the same initial
positions, for every controller), prints a table and writes, under ``--out`` (default
``results/baselines``),
``{scenario}__n{n}.csv`` (one row per run), ``.json`` (settings, H*, summary and runs) and
``.png`` (H_V over time, mean and spread over seeds, with H* as a dashed line). Bad
arguments and an unwritable ``--out`` are reported (exit code 2, the usage line and the
error) before any episode runs.

Metrics per run:

- ``final_cost``: H_V (raw, eq. (3)) at the end of the episode;
- ``gap_pct``: 100 (H_V - H*) / H*, with H* from :func:`baselines.optimal_cost` for the
  density at the episode's final time;
- ``steps_to_1pct``: first step after which H_V stays within 1 % of its final value;
- ``covering_radius``: max over Q of the distance to the nearest agent (p-center cost);
- ``control_effort``: sum over steps and agents of ||u||^2 dt for the applied physical
  command u;
- ``normalized_cost``: H_V at the end divided by H_V at the start (the partial-knowledge
  task's score, as in CoverageControl);
- ``exploration_ratio``: share of the total mass the team has sensed by the end
  (``knowledge="sensed"`` scenarios such as ``lpac``; undefined otherwise).

Undefined values (no H*, no exploration under full knowledge) print as ``n/a`` (a column
that is undefined for every controller is left out) and are ``null`` in the JSON.

A controller may carry parameters: ``decentralized_cvt:unknown_importance=0.5`` (several
separated by ``;``). Scenarios that draw a new density every episode (``lpac``) have no
single H*: the gap column is then skipped (use the normalized cost).

Each controller runs with the dynamics it is designed for (``lloyd``: single integrator,
``pd``: double integrator, ``unicycle``: unicycle, ...) unless ``--dynamics`` is given;
``distributed_lloyd`` senses with the growing-radius rule (``sensing_radius="adaptive"``)
unless ``--sensing-radius`` is given.
"""

from __future__ import annotations

import argparse
import csv
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from baselines._cli import RESULTS, check_output_dir, report_bad_arguments, write_json
from baselines.controllers import CONTROLLERS, make_controller
from baselines.optimal import optimal_cost
from baselines.rollout import Rollout, rollout
from coverage_env.scenarios import get_scenario, scenario_names

__all__ = ["RunMetrics", "Evaluation", "evaluate", "format_table", "main"]

_METRICS = (
    "final_cost",
    "gap_pct",
    "steps_to_1pct",
    "covering_radius",
    "control_effort",
    "normalized_cost",
    "exploration_ratio",
)


@dataclass(frozen=True)
class RunMetrics:
    """Scores of one (controller, seed) episode (see the module docstring)."""

    controller: str
    dynamics: str
    seed: int
    final_cost: float
    gap_pct: float
    steps_to_1pct: int
    covering_radius: float
    control_effort: float
    steps: int
    normalized_cost: float = float("nan")
    exploration_ratio: float = float("nan")


@dataclass
class Evaluation:
    """Result of :func:`evaluate`.

    Attributes
    ----------
    scenario, n_agents, seeds : the settings.
    optimal_cost : H* (NaN when not computed).
    runs : one :class:`RunMetrics` per (controller, seed).
    cost_curves : controller -> (seeds, T + 1) H_V over time.
    times : (T + 1,) time axis of the curves.
    """

    scenario: str
    n_agents: int
    seeds: list[int]
    optimal_cost: float
    runs: list[RunMetrics] = field(default_factory=list)
    cost_curves: dict[str, np.ndarray] = field(default_factory=dict)
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def summary(self) -> list[dict[str, Any]]:
        """Per controller: mean and std of every metric over seeds."""
        out = []
        for name in dict.fromkeys(r.controller for r in self.runs):
            rows = [r for r in self.runs if r.controller == name]
            s: dict[str, Any] = {
                "controller": name,
                "dynamics": rows[0].dynamics,
                "runs": len(rows),
            }
            for m in _METRICS:
                v = np.array([getattr(r, m) for r in rows], dtype=np.float64)
                s[f"{m}_mean"] = float(np.mean(v))
                s[f"{m}_std"] = float(np.std(v))
            out.append(s)
        return out


def _default_dynamics(name: str) -> str:
    """The first registered model the law supports (its own: lloyd the single integrator,
    pd the double integrator, unicycle the unicycle)."""
    supported = CONTROLLERS[_split(name)[0]].supported_dynamics
    if not supported:
        raise ValueError(f"controller {name!r} supports none of the registered dynamics")
    return supported[0]


def _split(spec: str) -> tuple[str, dict[str, Any]]:
    """``"name:key=value;key=value"`` -> (name, parameters); values are numbers or strings."""
    name, _, rest = spec.partition(":")
    params: dict[str, Any] = {}
    for item in filter(None, (x.strip() for x in rest.split(";"))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"controller parameter {item!r} in {spec!r} is not key=value")
        try:
            params[key.strip()] = float(value) if "." in value or "e" in value else int(value)
        except ValueError:
            params[key.strip()] = value.strip()
    return name.strip(), params


def _parse_controllers(spec: str | Sequence[str]) -> list[str]:
    names = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    names = [s for s in names if s]
    if not names:
        raise ValueError("no controllers given")
    for s in names:
        name, params = _split(s)
        if name not in CONTROLLERS:
            raise ValueError(f"unknown controller {name!r}; choose from {', '.join(CONTROLLERS)}")
        try:
            make_controller(name, **params)
        except TypeError as err:
            raise ValueError(f"bad parameters for controller {name!r}: {err}") from None
    return names


def _parse_radius(value: str | float | None) -> float | str | None:
    if value is None or value == "adaptive":
        return value
    if isinstance(value, str) and value.lower() == "none":
        return None
    try:
        r = float(value)
    except ValueError:
        raise ValueError(
            f"sensing radius must be 'none', 'adaptive' or a number, got {value!r}"
        ) from None
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"sensing radius must be positive, got {value!r}")
    return r


def _run_metrics(r: Rollout, h_star: float, explored: float = float("nan")) -> RunMetrics:
    gap = 100.0 * (r.final_cost - h_star) / h_star if np.isfinite(h_star) and h_star > 0 else np.nan
    c0 = float(r.cost[0])
    return RunMetrics(
        controller=r.controller,
        dynamics=r.dynamics,
        seed=int(r.seed) if r.seed is not None else -1,
        final_cost=r.final_cost,
        gap_pct=float(gap),
        steps_to_1pct=r.steps_to_within(0.01),
        covering_radius=float(r.covering_radius[-1]),
        control_effort=r.control_effort,
        steps=r.steps,
        normalized_cost=r.final_cost / c0 if c0 > 0 else float("nan"),
        exploration_ratio=explored,
    )


def evaluate(
    scenario: str = "paper-fig1",
    controllers: str | Sequence[str] = ("lloyd", "pcenter", "random"),
    n_agents: int | None = None,
    seeds: int = 10,
    *,
    seed_offset: int = 0,
    max_cycles: int | None = None,
    dynamics: str | None = None,
    sensing_radius: float | str | None = None,
    optimal: bool = True,
    optimal_starts: int = 8,
    progress: bool = True,
) -> Evaluation:
    """Run every controller on ``seeds`` seeds of ``scenario`` and score the runs.

    Parameters
    ----------
    scenario : a name from :func:`coverage_env.scenarios.scenario_names`.
    controllers : names (comma-separated string or sequence) from ``CONTROLLERS``.
    n_agents, max_cycles : env settings (None: the scenario's defaults).
    seeds : number of seeds; seeds are ``seed_offset .. seed_offset + seeds - 1``.
    dynamics : force one dynamics for all controllers (those that do not support it are
        rejected); None runs each with its own.
    sensing_radius : env sensing for all controllers (None: exact cells, except
        ``distributed_lloyd`` which then uses ``"adaptive"``).
    optimal : compute H* (multi-start Lloyd + L-BFGS-B) for the gap column.
    progress : show a tqdm progress bar.
    """
    from coverage_env import voronoi_coverage_v0

    sampled = get_scenario(scenario).sample_density is not None  # validates the name
    names = _parse_controllers(controllers)
    if sampled:
        optimal = False  # a new density every episode: no single H*
    if isinstance(seeds, bool) or int(seeds) != seeds or seeds < 1:
        raise ValueError(f"seeds must be an integer >= 1, got {seeds!r}")
    if int(seed_offset) != seed_offset or seed_offset < 0:
        raise ValueError(f"seed_offset must be an integer >= 0, got {seed_offset!r}")
    plan = []
    for name in names:
        dyn = dynamics or _default_dynamics(name)
        if not CONTROLLERS[_split(name)[0]].supports(dyn):
            raise ValueError(f"controller {name!r} does not support dynamics {dyn!r}")
        radius = sensing_radius
        if radius is None and name == "distributed_lloyd":
            radius = "adaptive"
        plan.append((name, dyn, radius))
    seed_list = list(range(int(seed_offset), int(seed_offset) + int(seeds)))

    def make_env(dyn: str, radius: float | str | None):
        return voronoi_coverage_v0.parallel_env(
            scenario=scenario,
            n_agents=n_agents,
            max_cycles=max_cycles,
            dynamics=dyn,
            sensing_radius=radius,
        )

    probe = make_env(plan[0][1], None)
    n = len(probe.possible_agents)
    t_end = probe.max_cycles * probe.config.dt
    h_star = np.nan
    if optimal:
        cfg = probe.config
        t_opt = 0.0 if cfg.density.is_static else t_end
        h_star = optimal_cost(cfg.domain, cfg.density, n, t=t_opt, n_starts=optimal_starts).cost
    ev = Evaluation(scenario=scenario, n_agents=n, seeds=seed_list, optimal_cost=float(h_star))

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=len(plan) * len(seed_list), desc=f"{scenario} n={n}", unit="run", mininterval=0.5
        )
    for name, dyn, radius in plan:
        env = make_env(dyn, radius)
        base, params = _split(name)
        ctrl = make_controller(base, **params)
        sensed = env.task.knowledge.sensed
        curves = []
        for s in seed_list:
            r = rollout(env, ctrl, seed=s)
            explored = env.exploration_ratio if sensed else float("nan")
            ev.runs.append(replace(_run_metrics(r, h_star, explored), controller=name))
            curves.append(r.cost)
            if ev.times.size < r.times.size:
                ev.times = r.times
            if bar is not None:
                bar.set_postfix_str(name)
                bar.update(1)
        width = max(c.size for c in curves)
        # an episode that ended early (all agents failed) holds its last value
        ev.cost_curves[name] = np.array(
            [np.pad(c, (0, width - c.size), mode="edge") for c in curves]
        )
        env.close()
    if bar is not None:
        bar.close()
    return ev


def _pm(mean: float, std: float, fm: str, fs: str) -> str:
    """``mean +- std``, or ``n/a`` where the metric is undefined (NaN)."""
    if not np.isfinite(mean):
        return "n/a"
    return f"{mean:{fm}} +- {std:{fs}}"


def format_table(ev: Evaluation) -> str:
    """The summary as a fixed-width text table (mean +- std over seeds)."""
    has_opt = bool(np.isfinite(ev.optimal_cost))
    h_text = f"{ev.optimal_cost:.6g}" if has_opt else "n/a (not computed)"
    head = f"scenario {ev.scenario}, n = {ev.n_agents}, {len(ev.seeds)} seeds, H* = {h_text}"
    cols = [
        "controller",
        "dynamics",
        "final H_V",
        "gap to H* %",
        "steps to 1%",
        "cov. radius",
        "effort",
    ]
    sensed = any(np.isfinite(r.exploration_ratio) for r in ev.runs)
    if sensed:
        cols[3:3] = ["normalized cost", "explored"]
    rows = []
    for s in ev.summary():
        row = [
            s["controller"],
            s["dynamics"],
            f"{s['final_cost_mean']:.5g} +- {s['final_cost_std']:.3g}",
            _pm(s["gap_pct_mean"], s["gap_pct_std"], ".2f", ".2f"),
            f"{s['steps_to_1pct_mean']:.1f} +- {s['steps_to_1pct_std']:.1f}",
            f"{s['covering_radius_mean']:.4f} +- {s['covering_radius_std']:.4f}",
            f"{s['control_effort_mean']:.3f} +- {s['control_effort_std']:.3f}",
        ]
        if sensed:
            row[3:3] = [
                f"{s['normalized_cost_mean']:.3f} +- {s['normalized_cost_std']:.3f}",
                f"{s['exploration_ratio_mean']:.3f} +- {s['exploration_ratio_std']:.3f}",
            ]
        rows.append(row)
    if not has_opt:  # no single H* (a new density every episode, or --no-optimal)
        k = cols.index("gap to H* %")
        cols = cols[:k] + cols[k + 1 :]
        rows = [r[:k] + r[k + 1 :] for r in rows]
    w = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    line = lambda cells: "  ".join(c.ljust(w[i]) for i, c in enumerate(cells))  # noqa: E731
    return "\n".join([head, line(cols), line(["-" * x for x in w]), *map(line, rows)])


def write_outputs(ev: Evaluation, out_dir: str | Path) -> dict[str, Path]:
    """Write the CSV, JSON and PNG of ``ev`` into ``out_dir``; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{ev.scenario}__n{ev.n_agents}"
    paths = {"csv": out / f"{stem}.csv", "json": out / f"{stem}.json", "png": out / f"{stem}.png"}
    with open(paths["csv"], "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(asdict(ev.runs[0])))
        wr.writeheader()
        for r in ev.runs:
            wr.writerow(asdict(r))
    doc = {
        "scenario": ev.scenario,
        "n_agents": ev.n_agents,
        "seeds": ev.seeds,
        "optimal_cost": ev.optimal_cost,
        "summary": ev.summary(),
        "runs": [asdict(r) for r in ev.runs],
    }
    write_json(paths["json"], doc)  # null, not NaN, where a value is undefined
    plot_costs(ev, paths["png"])
    return paths


def plot_costs(ev: Evaluation, path: str | Path) -> None:
    """PNG of H_V over time per controller (median line, 10-90 % band over seeds)."""
    from baselines.plotting import import_pyplot

    plt = import_pyplot()
    fig, ax = plt.subplots(figsize=(8.6, 4.2))
    for name, curves in ev.cost_curves.items():
        t = ev.times[: curves.shape[1]]
        med = np.median(curves, axis=0)
        lo, hi = np.percentile(curves, [10, 90], axis=0)
        (ln,) = ax.plot(t, med, lw=1.6, label=name)
        ax.fill_between(t, lo, hi, color=ln.get_color(), alpha=0.18, lw=0)
    if np.isfinite(ev.optimal_cost):
        ax.axhline(ev.optimal_cost, color="black", ls="--", lw=1.0, label="H* (near-optimal)")
    ax.set_yscale("log")
    ax.set_xlabel("time t")
    ax.set_ylabel("H_V (locational cost)")
    ax.set_title(f"{ev.scenario}, n = {ev.n_agents}, {len(ev.seeds)} seeds (median, 10-90 %)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8.5, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (see the module docstring)."""
    p = argparse.ArgumentParser(
        prog="python -m baselines.evaluate",
        description="Score the paper's controllers on a coverage scenario over several seeds.",
    )
    p.add_argument("--scenario", default="paper-fig1", choices=scenario_names())
    p.add_argument(
        "--controllers",
        default="lloyd,pcenter,random",
        help=f"comma-separated, from: {', '.join(CONTROLLERS)}",
    )
    p.add_argument("--n-agents", type=int, default=None, help="default: the scenario's")
    p.add_argument("--seeds", type=int, default=10, help="number of seeds (0 .. seeds-1)")
    p.add_argument("--seed-offset", type=int, default=0)
    p.add_argument("--max-cycles", type=int, default=None, help="default: the scenario's")
    p.add_argument("--dynamics", default=None, help="force one dynamics for all controllers")
    p.add_argument("--sensing-radius", default=None, help="'none', 'adaptive' or a number")
    p.add_argument("--no-optimal", action="store_true", help="skip the H* computation")
    p.add_argument("--optimal-starts", type=int, default=8)
    p.add_argument(
        "--out", default=str(RESULTS / "baselines"), help="output folder (default: %(default)s)"
    )
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    try:
        check_output_dir(a.out)  # before the work, not after it
        ev = evaluate(
            a.scenario,
            a.controllers,
            a.n_agents,
            a.seeds,
            seed_offset=a.seed_offset,
            max_cycles=a.max_cycles,
            dynamics=a.dynamics,
            sensing_radius=_parse_radius(a.sensing_radius),
            optimal=not a.no_optimal,
            optimal_starts=a.optimal_starts,
            progress=not a.no_progress,
        )
    except ValueError as e:
        return report_bad_arguments(p, e)
    print(format_table(ev))
    paths = write_outputs(ev, a.out)
    print("wrote " + ", ".join(str(v) for v in paths.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
