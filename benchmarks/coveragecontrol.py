"""Side by side with CoverageControl 1.3.1 on instances it draws itself.

``python -m benchmarks.coveragecontrol [--instances 3] [--steps 600] [--from DIR]
[--policy training/models/lpac_gnn] [--out results/coveragecontrol] [--speed ROUNDS]``

CoverageControl (``coverage_control==1.3.1``) draws each instance with its own
``CoverageSystem(Parameters)``: 32 features and 32 start positions under the parameters of
its LPAC files (``params/coverage_control_params.toml``: sigma 40-60, mass 6-10, truncation
2, map 1024, sensor 64, communication range 128, speed 5, dt 0.2; :data:`CC_PARAMS`), and
writes them with ``WriteEnvironment`` as ``K.env`` (its IDF format) and ``K.pos`` under
``OUT/instances/``. Both sides then read those files: CoverageControl with
``WorldIDF(params, K.env)`` and ``CoverageSystem(params, world_idf, K.pos)``, this package with
:func:`coverage_env.coveragecontrol.read_instance` into the ``lpac`` scenario. ``--from DIR``
reruns the instances saved in DIR (its ``*.env`` / ``*.pos`` pairs) instead of drawing.

Per instance, for ``--steps`` steps (600: ``params/eval.toml``'s ``NumSteps``), the
normalized cost H(steps) / H(0) and the wall milliseconds per step of CoverageControl's
``ClairvoyantCVT``, ``CentralizedCVT`` and ``DecentralizedCVT`` (``ComputeActions`` +
``GetActions`` + ``StepActions``; a run that reports convergence stops there and keeps its
cost, as CoverageControl's ``eval_single_env.py`` does) and of ``clairvoyant``,
``centralized_cvt`` and ``decentralized_cvt`` here (``act`` + ``env.step``, timed by
:func:`benchmarks.lpac.timed_episode`), plus the learned LPAC policy in ``--policy``
(:class:`training.lpac.LPACPolicy`, ``observation="maps"``) when that folder holds one.
CoverageControl's cost is its ``GetObjectiveValue`` (on its 1024 x 1024 map), ours the env's
H_V; neither side's cost evaluation is timed, but ``env.step`` here includes the exact
partition that the clairvoyant and the rewards use.

Prints a table and the goals (each baseline within 10 % of CoverageControl's on average;
the policy below CoverageControl's CentralizedCVT on average and below its DecentralizedCVT
on every instance) and writes ``OUT/coveragecontrol.json`` (every cost curve). Without
``coverage_control`` 1.3.1 it prints how to install it and exits 0.

``--speed ROUNDS`` only times the pairs (:func:`speed`): in each of ROUNDS rounds
CoverageControl's controller and then ours run the first ``--steps`` steps of every instance,
and the table keeps the medians over rounds of each side's wall ms per step and of their
ratio, beside the speed goals (ours + step at most 1/20 of ClairvoyantCVT's time and 1/10 of
DecentralizedCVT's). ``python -m benchmarks`` prints the same rows on one drawn instance.

Installing: ``coverage_control`` 1.3.1's package imports torch, torch_geometric and
torchvision at import. Where torchvision cannot load (PyPI's torchvision wheels are built
against CUDA torch and fail on the CPU build this project pins: ``operator torchvision::nms
does not exist``), its compiled core ``coverage_control._core``, which holds everything this
benchmark uses, is loaded directly and a note says so.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import importlib.util
import os
import statistics
import sys
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from baselines._cli import write_json
from benchmarks.lpac import timed_episode

CC_VERSION = "1.3.1"
INSTALL = (
    "python3 -m venv .venv-cc && .venv-cc/bin/pip install -c constraints.txt "
    "-e '.[train,coveragecontrol]'\n"
    "  .venv-cc/bin/python -m benchmarks.coveragecontrol"
)
# CoverageControl 1.3.1's params/coverage_control_params.toml (the LPAC papers' parameters),
# read by its Parameters(path); EpisodeSteps is set to --steps
CC_PARAMS = """\
NumRobots = 32
NumFeatures = 32
NumPolygons = 0
MaxVertices = 10
PolygonRadius = 64
[IO]
PlotScale = 1.0
[Environment]
[Environment.Maps]
Resolution = 1
WorldMapSize = 1024
RobotMapSize = 1024
LocalMapSize = 256
[Environment.Maps.UpdateSettings]
UpdateRobotMap = true
UpdateSensorView = true
UpdateExplorationMap = false
UpdateSystemMap = true
[Environment.IDF]
NumGaussianFeatures = 32
TruncationBND = 2
Norm = 1
MinSigma = 40
MaxSigma = 60
MinPeak = 6
MaxPeak = 10
UnknownImportance = 0.5
RobotMapUseUnknownImportance = false
[RobotModel]
SensorSize = 64
CommunicationRange = 128
MaxRobotSpeed = 5
RobotInitDist = 1024
RobotPosHistorySize = 40
TimeStep = 0.2
[RobotModel.AddNoise]
AddNoisePositions = false
PositionsNoiseSigma = 0.1
[Algorithm]
EpisodeSteps = {steps}
CheckOscillations = true
[Algorithm.Global-CVT]
LloydMaxIterations = 1000
LloydNumTries = 20
[Algorithm.Exploration]
NumFrontiers = 10
"""
# CoverageControl's controller -> this package's
PAIRS = {
    "ClairvoyantCVT": "clairvoyant",
    "CentralizedCVT": "centralized_cvt",
    "DecentralizedCVT": "decentralized_cvt",
}
GOAL_RATIO = 1.10  # our baselines: within 10 % of CoverageControl's, mean over instances


@dataclass
class Run:
    """One controller on one instance."""

    side: str  # "coveragecontrol" or "coverage_env"
    controller: str
    instance: str
    normalized_cost: float
    ms_per_step: float
    steps: int
    cost: list[float] = field(repr=False)


def load_coveragecontrol() -> tuple[ModuleType | None, str]:
    """CoverageControl's compiled core (the module holding ``Parameters``, ``WorldIDF``,
    ``CoverageSystem`` and the CVT controllers) and a note, or (None, why not)."""
    try:
        version = importlib.metadata.version("coverage_control")
    except importlib.metadata.PackageNotFoundError:
        return None, "coverage_control is not installed"
    if version != CC_VERSION:
        return None, f"this benchmark needs coverage_control=={CC_VERSION}, found {version}"
    try:
        import coverage_control._core as core  # the package imports torch, torchvision, pyg

        return core, f"coverage_control {version}"
    except Exception as e:  # noqa: BLE001 - any failure of its optional imports
        why = f"{type(e).__name__}: {e}"
    loaded = (
        f"coverage_control {version}: its package does not import ({why}); its compiled "
        "core loaded directly (the CVT controllers need nothing else)"
    )
    core = sys.modules.get("coverage_control._core")  # imported before the package failed
    if core is not None:
        return core, loaded
    dist = importlib.metadata.distribution("coverage_control")
    sos = [
        f for f in dist.files or [] if f.name.startswith("_core.") and f.suffix in (".so", ".pyd")
    ]
    if not sos:
        return None, f"coverage_control {version} does not import ({why}) and has no _core"
    spec = importlib.util.spec_from_file_location(
        "coverage_control._core", Path(str(dist.locate_file(sos[0])))
    )
    if spec is None or spec.loader is None:
        return None, f"coverage_control {version} does not import ({why})"
    core = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(core)
    return core, loaded


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence what compiled code writes to the process's stdout (CoverageControl prints
    its parameters and a CUDA probe from C++)."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(devnull)
        os.close(saved)


def cc_parameters(core: ModuleType, out: Path, steps: int) -> Any:
    path = out / "coverage_control_params.toml"
    path.write_text(CC_PARAMS.format(steps=steps))
    with quiet_stdout():
        return core.Parameters(str(path))


def draw_instances(core: ModuleType, params: Any, folder: Path, n: int) -> list[tuple[Path, Path]]:
    """``n`` instances drawn by CoverageControl, written as ``K.env`` and ``K.pos``."""
    folder.mkdir(parents=True, exist_ok=True)
    pairs = []
    for k in range(n):
        env_file, pos_file = folder / f"{k}.env", folder / f"{k}.pos"
        with quiet_stdout():
            core.CoverageSystem(params).WriteEnvironment(str(pos_file), str(env_file))
        pairs.append((env_file, pos_file))
    return pairs


def saved_instances(folder: Path) -> list[tuple[Path, Path]]:
    pairs = [(e, e.with_suffix(".pos")) for e in sorted(folder.glob("*.env"))]
    pairs = [(e, p) for e, p in pairs if p.exists()]
    if not pairs:
        raise SystemExit(f"no instances (K.env with K.pos) in {str(folder)!r}")
    return pairs


def run_cc(
    core: ModuleType, params: Any, algo: str, env_file: Path, pos_file: Path, steps: int
) -> Run:
    with quiet_stdout():
        world = core.WorldIDF(params, str(env_file))
        env = core.CoverageSystem(params, world, str(pos_file))
        alg = getattr(core, algo)(params, env)
    cost = [float(env.GetObjectiveValue())]
    elapsed = 0.0
    done = 0
    while done < steps:
        t0 = time.perf_counter()
        alg.ComputeActions()
        actions = alg.GetActions()
        if env.StepActions(actions):
            raise RuntimeError(f"CoverageControl's {algo} reported an error in step {done + 1}")
        elapsed += time.perf_counter() - t0
        done += 1
        cost.append(float(env.GetObjectiveValue()))
        if alg.IsConverged():
            break
    cost += [cost[-1]] * (steps - done)
    return Run("coveragecontrol", algo, env_file.stem, cost[-1] / cost[0],
               elapsed / max(done, 1) * 1e3, done, cost)  # fmt: skip


def _env(env_file: Path, pos_file: Path, steps: int, **kw: Any) -> Any:
    from coverage_env import voronoi_coverage_v0
    from coverage_env.coveragecontrol import read_instance

    inst = read_instance(env_file, pos_file)
    return voronoi_coverage_v0.parallel_env(scenario="lpac", max_cycles=steps, **inst, **kw)


def run_ours(name: str, env_file: Path, pos_file: Path, steps: int, policy: Any = None) -> Run:
    from baselines import make_controller

    if policy is None:
        env = _env(env_file, pos_file, steps)
        ctrl = make_controller(name)
    else:
        from training.evaluate import ObservationTap

        env = ObservationTap(_env(env_file, pos_file, steps, observation="maps"))
        policy.check_env(env)
        ctrl = policy.controller(env, name)
    t_ctrl, t_step, cost = timed_episode(env, ctrl, steps)
    done = len(cost) - 1
    cost += [cost[-1]] * (steps - done)
    return Run("coverage_env", name, env_file.stem, cost[-1] / cost[0], t_ctrl + t_step, done, cost)


def load_policy(folder: Path) -> tuple[Any, str]:
    if not (folder / "model.pt").exists():
        return None, f"no learned policy at {str(folder / 'model.pt')!r}: its row is skipped"
    try:
        import torch

        from training.lpac import LPACPolicy

        torch.set_num_threads(1)  # torch's threads beside the env's compiled kernels slow both
        return LPACPolicy.load(folder), f"learned policy: {folder}"
    except (ImportError, ValueError) as e:
        return None, f"the learned policy in {str(folder)!r} does not load ({e}): skipped"


def table(runs: list[Run], instances: list[str], policy_name: str | None) -> list[str]:
    by = {(r.side, r.controller, r.instance): r for r in runs}
    lines = [
        "| instance | controller (CoverageControl / here) | H(T)/H(0) CC | H(T)/H(0) here "
        "| here / CC | ms/step CC | ms/step here |",
        "|---|---|---|---|---|---|---|",
    ]
    for inst in instances:
        for cc_name, ours in PAIRS.items():
            a, b = by[("coveragecontrol", cc_name, inst)], by[("coverage_env", ours, inst)]
            lines.append(
                f"| {inst} | {cc_name} / {ours} | {a.normalized_cost:.3f} | "
                f"{b.normalized_cost:.3f} | {b.normalized_cost / a.normalized_cost:.2f} | "
                f"{a.ms_per_step:.1f} | {b.ms_per_step:.1f} |"
            )
        if policy_name is not None:
            p = by[("coverage_env", policy_name, inst)]
            lines.append(
                f"| {inst} | - / {policy_name} | - | {p.normalized_cost:.3f} | - | - | "
                f"{p.ms_per_step:.1f} |"
            )
    return lines


def goals(runs: list[Run], instances: list[str], policy_name: str | None) -> list[str]:
    by = {(r.side, r.controller, r.instance): r.normalized_cost for r in runs}
    out = []
    for cc_name, ours in PAIRS.items():
        ratios = [
            by[("coverage_env", ours, i)] / by[("coveragecontrol", cc_name, i)] for i in instances
        ]
        m = statistics.fmean(ratios)
        ok = "met" if m <= GOAL_RATIO else "missed"
        out.append(
            f"{ours}: here / CoverageControl's {cc_name} = {m:.3f} on average "
            f"(per instance {', '.join(f'{r:.2f}' for r in ratios)}); goal <= {GOAL_RATIO:.2f}: {ok}"
        )
    if policy_name is not None:
        pol = [by[("coverage_env", policy_name, i)] for i in instances]
        cen = [by[("coveragecontrol", "CentralizedCVT", i)] for i in instances]
        dec = [by[("coveragecontrol", "DecentralizedCVT", i)] for i in instances]
        wins = sum(p < d for p, d in zip(pol, dec))
        out.append(
            f"{policy_name}: mean {statistics.fmean(pol):.3f} against CoverageControl's "
            f"CentralizedCVT {statistics.fmean(cen):.3f} "
            f"({'below' if statistics.fmean(pol) < statistics.fmean(cen) else 'not below'}); "
            f"below its DecentralizedCVT on {wins} of {len(instances)} instances"
        )
    return out


SPEED_GOAL = {"clairvoyant": 20.0, "decentralized_cvt": 10.0}  # CoverageControl / here


@dataclass
class Speed:
    """Wall ms per step (controller + step) of one pair, medians over interleaved rounds."""

    cc: str
    ours: str
    cc_ms: float
    ours_ms: float
    ratio: float  # median over rounds of CoverageControl's ms / ours, each round one pair
    rounds: list[tuple[float, float]] = field(repr=False)

    def row(self) -> str:
        goal = SPEED_GOAL.get(self.ours)
        verdict = (
            "-" if goal is None else f">= {goal:.0f} x: {'met' if self.ratio >= goal else 'missed'}"
        )
        return (
            f"| {self.cc} / {self.ours} | {self.cc_ms:.2f} | {self.ours_ms:.2f} | "
            f"{self.ratio:.1f} x | {verdict} |"
        )


def speed(
    core: ModuleType, params: Any, pairs: list[tuple[Path, Path]], steps: int, rounds: int
) -> list[Speed]:
    """Each pair of :data:`PAIRS` timed side by side: in every round, on every instance,
    CoverageControl's controller and then ours run the instance's first ``steps`` steps from
    its saved start (both timed as in :func:`run_cc` and :func:`run_ours`). A round's ratio
    is CoverageControl's total wall time per step over ours (its instances pooled); the
    result keeps the medians over rounds, so that a change of the machine's load between
    rounds moves both sides."""
    for ours in PAIRS.values():  # warm-up: compile or load this package's kernels
        run_ours(ours, *pairs[0], 3)
    out = []
    for cc_name, ours in PAIRS.items():
        per: list[tuple[float, float]] = []
        for _ in range(rounds):
            a = b = 0.0
            for env_file, pos_file in pairs:
                a += run_cc(core, params, cc_name, env_file, pos_file, steps).ms_per_step
                b += run_ours(ours, env_file, pos_file, steps).ms_per_step
            per.append((a / len(pairs), b / len(pairs)))
        out.append(
            Speed(
                cc_name, ours, statistics.median(x for x, _ in per),
                statistics.median(y for _, y in per), statistics.median(x / y for x, y in per),
                per,
            )
        )  # fmt: skip
    return out


SPEED_HEAD = [
    "| CoverageControl / here | ms/step CC | ms/step here | CC / here | goal |",
    "|---|---|---|---|---|",
]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.coveragecontrol", description=(__doc__ or "").splitlines()[0]
    )
    ap.add_argument("--instances", type=int, default=3, help="instances CoverageControl draws")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--from", dest="from_dir", type=Path, default=None,
                    help="rerun the K.env / K.pos instances saved in this folder")  # fmt: skip
    ap.add_argument("--policy", type=Path, default=Path("training/models/lpac_gnn"))
    ap.add_argument("--out", type=Path, default=Path("results/coveragecontrol"))
    ap.add_argument("--speed", type=int, default=0, metavar="ROUNDS",
                    help="only time the pairs side by side: ROUNDS interleaved rounds of "
                    "--steps steps on each instance (no cost table)")  # fmt: skip
    a = ap.parse_args(argv)
    if a.instances < 1 or a.steps < 1 or a.speed < 0:
        ap.error("--instances and --steps must be at least 1, --speed at least 0")
    core, note = load_coveragecontrol()
    if core is None:
        print(f"{note}. To run this benchmark, install it beside this package:\n  {INSTALL}")
        return 0
    print(note)
    a.out.mkdir(parents=True, exist_ok=True)
    params = cc_parameters(core, a.out, a.steps)
    if a.from_dir is not None:
        pairs = saved_instances(a.from_dir)
    else:
        pairs = draw_instances(core, params, a.out / "instances", a.instances)
    print(f"{len(pairs)} instances in {pairs[0][0].parent}")
    if a.speed:
        rows = speed(core, params, pairs, a.steps, a.speed)
        print(f"\nwall ms per step (controller + step), {a.steps} steps from each start, "
              f"medians of {a.speed} interleaved rounds")  # fmt: skip
        print("\n".join(SPEED_HEAD + [r.row() for r in rows]))
        return 0
    policy, pnote = load_policy(a.policy)
    print(pnote)
    policy_name = "lpac_policy" if policy is not None else None
    # warm-up: compile or load this package's kernels before anything is timed
    for ours in PAIRS.values():
        run_ours(ours, *pairs[0], 3)
    if policy is not None:
        run_ours(policy_name, *pairs[0], 3, policy)  # type: ignore[arg-type]
    runs: list[Run] = []
    for env_file, pos_file in pairs:
        for cc_name, ours in PAIRS.items():
            for r in (
                run_cc(core, params, cc_name, env_file, pos_file, a.steps),
                run_ours(ours, env_file, pos_file, a.steps),
            ):
                runs.append(r)
                print(f"  {r.instance} {r.side} {r.controller}: {r.normalized_cost:.3f}, "
                      f"{r.ms_per_step:.1f} ms/step ({r.steps} steps)", flush=True)  # fmt: skip
        if policy is not None:
            r = run_ours(policy_name, env_file, pos_file, a.steps, policy)  # type: ignore[arg-type]
            runs.append(r)
            print(f"  {r.instance} here {r.controller}: {r.normalized_cost:.3f}", flush=True)
    instances = [e.stem for e, _ in pairs]
    print(f"\nnormalized cost H({a.steps}) / H(0) and ms per step (controller + env step)")
    print("\n".join(table(runs, instances, policy_name)))
    summary = goals(runs, instances, policy_name)
    print("\n" + "\n".join(summary))
    path = a.out / "coveragecontrol.json"
    write_json(path, {
        "coverage_control": note,
        "steps": a.steps,
        "parameters": CC_PARAMS.format(steps=a.steps),
        "instances": [[str(e), str(p)] for e, p in pairs],
        "policy": pnote,
        "goals": summary,
        "runs": [asdict(r) for r in runs],
    }, indent=1)  # fmt: skip
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
