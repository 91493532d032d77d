"""An LPAC-class decentralized policy: a CNN over each agent's egocentric maps, a graph neural
network whose messages pass only along the communication graph, an MLP head.

Usage
-----
    python -m training.imitate --policy lpac --scenarios lpac --seed 0 \\
        --out training/models/lpac_gnn      # the shipped model's settings (about 40 min)
    python -m training.evaluate --model training/models/lpac_gnn/model.pt --seeds 20

The architecture follows LPAC (Agarwal, Muthukrishnan, Gosrich, Kumar, Ribeiro; the learned
policy of CoverageControl), scaled to train on two CPU cores:

- **Perception** (per agent): the maps of ``observation="maps"`` (sensed density, explored
  share, outside of Q, neighbours' x and y offsets; C = 5 channels of K x K over a window of
  side 2 R, R the communication range) through ``len(cnn)`` 3 x 3 convolutions of stride 2
  and a linear layer to ``cnn_out`` features.
- **Communication**: ``hops`` rounds of message passing on the graph of the agents within R
  of each other. In round k, agent i receives from each neighbour j the message
  ``MLP_k(h_i, h_j, (p_j - p_i) / R, |p_j - p_i| / R)`` (the offset is what a robot measures
  of a neighbour in range), averages them and updates ``h_i <- h_i + relu(W_k [h_i, mean])``.
- **Action**: an MLP of ``[h_i, z_i]`` to a velocity in [-1, 1]^2 (tanh), the env's action.

Decentralized at execution: agent i's action depends only on the maps of the agents at most
``hops`` communication hops from it, and their maps only on their own sensing and on their
one-hop neighbours' offsets, so on the positions of agents at most ``receptive_hops`` =
``hops + 1`` hops away (``tests/training/test_lpac.py`` moves an agent farther away and checks
that the action does not change). Inference is batched: one forward pass for B envs of n
agents (tensors (B, n, ...)); the messages are computed on the edges of the B graphs only (an edge list), so the cost grows
with the number of links, not with n^2.

Training is imitation of ``clairvoyant`` (the centralized planner that knows phi and every
position) with DAgger (:func:`train`): round 0 the expert drives; in round r each agent's
executed action is the expert's with probability ``beta ** r``, the learner's otherwise;
every ``every``-th state is labelled with the expert's action. After each round the network
is fitted (Adam, squared error) on all data so far. Data are stored as uint8 maps (a
quantisation of 1/255 of each channel's range).
"""

from __future__ import annotations

import json
import math
import platform
import shlex
import sys
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.controllers import Controller
from coverage_env.observations import MAP_CHANNELS, map_channel_bounds

__all__ = [
    "LPACConfig",
    "LPACNet",
    "LPACPolicy",
    "LPACController",
    "TrainArgs",
    "graph_inputs",
    "train",
]

_F = NDArray[np.float64]
_MAPS_LOW, _MAPS_HIGH = map_channel_bounds()  # the channels' ranges (uint8 quantisation)
_MAPS_SPAN = _MAPS_HIGH - _MAPS_LOW


@dataclass(frozen=True)
class LPACConfig:
    """Shape of an :class:`LPACNet`."""

    channels: int = len(MAP_CHANNELS)
    map_size: int = 32
    cnn: tuple[int, ...] = (8, 16, 32)
    cnn_out: int = 32
    hidden: int = 64
    hops: int = 3
    comm_range: float = 128.0

    def __post_init__(self) -> None:
        for name in ("channels", "map_size", "cnn_out", "hidden"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if isinstance(self.hops, bool) or not isinstance(self.hops, int) or self.hops < 0:
            raise ValueError(f"hops must be an integer >= 0, got {self.hops!r}")
        if not self.cnn or any(not isinstance(c, int) or c < 1 for c in self.cnn):
            raise ValueError(f"cnn must be positive integer widths, got {self.cnn!r}")
        if not (math.isfinite(self.comm_range) and self.comm_range > 0):
            raise ValueError(f"comm_range must be finite and positive, got {self.comm_range!r}")

    @property
    def receptive_hops(self) -> int:
        """Communication hops whose agents' positions can change an agent's action."""
        return self.hops + 1


def graph_inputs(positions: _F, comm_range: float, alive: NDArray[np.bool_] | None = None):
    """Offsets and adjacency of the communication graph: ``rel`` (..., n, n, 2) = (p_j - p_i)
    / R and ``adj`` (..., n, n) float32, 1 where 0 < |p_j - p_i| <= R (no self loops), both
    agents alive."""
    p = np.asarray(positions, dtype=np.float64)
    rel = (p[..., None, :, :] - p[..., :, None, :]) / comm_range
    d2 = np.einsum("...k,...k->...", rel, rel)
    n = p.shape[-2]
    adj = (d2 <= 1.0) & ~np.eye(n, dtype=bool)
    if alive is not None:
        a = np.asarray(alive, dtype=bool)
        adj &= a[..., :, None] & a[..., None, :]
    return rel.astype(np.float32), adj.astype(np.float32)


def _torch():
    try:
        import torch
    except ImportError as e:  # pragma: no cover - torch is in the train extra
        raise ValueError(
            f"the LPAC policy needs torch ({e}); install with pip install -e '.[train]'"
        ) from None
    return torch


def _build_net(cfg: LPACConfig):
    torch = _torch()
    nn = torch.nn

    class LPACNet(nn.Module):
        """CNN -> ``hops`` rounds of messages on the communication graph -> MLP."""

        def __init__(self, cfg: LPACConfig) -> None:
            super().__init__()
            self.cfg = cfg
            layers: list[Any] = []
            c_in, side = cfg.channels, cfg.map_size
            for c in cfg.cnn:
                layers += [nn.Conv2d(c_in, c, 3, stride=2, padding=1), nn.ReLU()]
                c_in, side = c, (side + 1) // 2
            layers += [nn.Flatten(), nn.Linear(c_in * side * side, cfg.cnn_out), nn.ReLU()]
            self.cnn = nn.Sequential(*layers)
            h = cfg.hidden
            self.enc = nn.Linear(cfg.cnn_out, h)
            self.msg = nn.ModuleList(
                nn.Sequential(nn.Linear(2 * h + 3, h), nn.ReLU(), nn.Linear(h, h))
                for _ in range(cfg.hops)
            )
            self.upd = nn.ModuleList(nn.Linear(2 * h, h) for _ in range(cfg.hops))
            self.head = nn.Sequential(
                nn.Linear(h + cfg.cnn_out, h), nn.ReLU(), nn.Linear(h, 2), nn.Tanh()
            )

        def forward(self, maps, rel, adj):
            """maps (B, n, C, K, K), rel (B, n, n, 2), adj (B, n, n) -> actions (B, n, 2).
            Messages are computed on the graph's edges only (an edge list of the B graphs)."""
            B, n = maps.shape[0], maps.shape[1]
            z = self.cnn(maps.reshape(B * n, *maps.shape[2:])).reshape(B * n, -1)
            h = torch.relu(self.enc(z))
            if self.cfg.hops:
                b, i, j = torch.nonzero(adj > 0, as_tuple=True)
                dst = b * n + i
                src = b * n + j
                r = rel[b, i, j]
                geo = torch.cat([r, torch.sqrt((r * r).sum(-1, keepdim=True))], -1)
                deg = torch.zeros(B * n, 1).index_add_(0, dst, torch.ones(dst.shape[0], 1))
                deg = deg.clamp(min=1.0)
                for msg, upd in zip(self.msg, self.upd, strict=True):
                    m = msg(torch.cat([h[dst], h[src], geo], -1))
                    agg = torch.zeros_like(h).index_add_(0, dst, m) / deg
                    h = h + torch.relu(upd(torch.cat([h, agg], -1)))
            return self.head(torch.cat([h, z], -1)).reshape(B, n, 2)

    return LPACNet(cfg)


def LPACNet(cfg: LPACConfig | None = None):  # noqa: N802 - a factory named as the class
    """A new (untrained) network of shape ``cfg`` (torch is imported only here)."""
    return _build_net(cfg or LPACConfig())


def encode_maps(maps: NDArray[np.float32]) -> NDArray[np.uint8]:
    """(..., 5, K, K) maps -> uint8 (1/255 of each channel's range)."""
    c = maps.shape[-3]
    lo = _MAPS_LOW[:c, None, None]
    span = _MAPS_SPAN[:c, None, None]
    return np.clip(np.rint((maps - lo) / span * 255.0), 0, 255).astype(np.uint8)


def decode_maps(codes: NDArray[np.uint8]) -> NDArray[np.float32]:
    c = codes.shape[-3]
    return (
        codes.astype(np.float32) * (_MAPS_SPAN[:c, None, None] / 255.0) + _MAPS_LOW[:c, None, None]
    )


class LPACPolicy:
    """A trained :class:`LPACNet` with its configuration: ``act`` maps and positions of a
    team (or of B teams) to actions. ``save(folder)`` writes ``model.pt`` (the weights) and
    ``policy.json`` (the configuration); :meth:`load` reads them back."""

    kind = "lpac"

    def __init__(self, cfg: LPACConfig | None = None, net: Any = None) -> None:
        self.cfg = cfg or LPACConfig()
        self.net = net if net is not None else LPACNet(self.cfg)
        self.net.eval()

    def act(
        self,
        maps: NDArray[np.float32],
        positions: _F,
        alive: NDArray[np.bool_] | None = None,
    ) -> NDArray[np.float32]:
        """Actions (n, 2) for maps (n, C, K, K) and positions (n, 2), or (B, n, 2) for
        (B, n, C, K, K) and (B, n, 2): deterministic, in [-1, 1]."""
        torch = _torch()
        m = np.asarray(maps, dtype=np.float32)
        single = m.ndim == 4
        if single:
            m = m[None]
            positions = np.asarray(positions)[None]
            alive = None if alive is None else np.asarray(alive)[None]
        want = (self.cfg.channels, self.cfg.map_size, self.cfg.map_size)
        if m.ndim != 5 or m.shape[2:] != want:
            raise ValueError(f"maps must have shape (B, n, {want}) or (n, {want}), got {m.shape}")
        rel, adj = graph_inputs(positions, self.cfg.comm_range, alive)
        with torch.no_grad():
            out = self.net(torch.from_numpy(m), torch.from_numpy(rel), torch.from_numpy(adj))
        a = out.numpy()
        return a[0] if single else a

    def save(self, folder: str | Path) -> Path:
        torch = _torch()
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        torch.save(self.net.state_dict(), folder / "model.pt")
        cfg = asdict(self.cfg)
        cfg["cnn"] = list(cfg["cnn"])
        (folder / "policy.json").write_text(json.dumps({"kind": self.kind, "config": cfg}))
        return folder / "model.pt"

    @classmethod
    def load(cls, path: str | Path) -> LPACPolicy:
        """From a ``model.pt`` (its ``policy.json`` beside it) or their folder."""
        torch = _torch()
        p = Path(path)
        if p.is_dir():
            p = p / "model.pt"
        meta = p.parent / "policy.json"
        if not p.exists() or not meta.exists():
            raise ValueError(f"no LPAC policy at {str(path)!r} (model.pt and policy.json)")
        try:
            spec = json.loads(meta.read_text())
            cfg = LPACConfig(**{**spec["config"], "cnn": tuple(spec["config"]["cnn"])})
        except (json.JSONDecodeError, KeyError, TypeError) as e:
            raise ValueError(f"{str(meta)!r} is not an LPAC policy description ({e})") from None
        pol = cls(cfg)
        try:
            state = torch.load(p, map_location="cpu", weights_only=True)
            pol.net.load_state_dict(state)
        except Exception as e:  # a damaged or foreign file: say which
            raise ValueError(f"cannot load the LPAC weights {str(p)!r}: {e}") from None
        pol.net.eval()
        return pol

    def controller(self, tap: Any, name: str = "lpac") -> LPACController:
        return LPACController(self, tap, name)

    def check_env(self, env: Any) -> None:
        """ValueError unless the env gives this policy's maps (``observation="maps"``, the
        same K and channels) and the same communication range."""
        if getattr(env, "observation_mode", None) != "maps":
            raise ValueError(
                "the LPAC policy reads observation='maps', the env gives "
                f"{getattr(env, 'observation_mode', None)!r}"
            )
        space = env.observation_space(env.possible_agents[0])["maps"]
        want = (self.cfg.channels, self.cfg.map_size, self.cfg.map_size)
        if tuple(space.shape) != want:
            raise ValueError(f"the policy takes maps of shape {want}, the env gives {space.shape}")
        r = env.task.knowledge.communication_range
        if r is None or not math.isclose(float(r), self.cfg.comm_range):
            raise ValueError(
                f"the policy was built for communication_range {self.cfg.comm_range}, "
                f"the env has {r}"
            )


class LPACController(Controller):
    """An :class:`LPACPolicy` as a baselines ``Controller``: it reads the agents' maps from
    the :class:`training.evaluate.ObservationTap` around the env and the positions the
    communication graph needs (each agent uses only its neighbours' offsets within range).
    It acts in the action space, so on any dynamics model (``needs`` of the base class)."""

    def __init__(self, policy: LPACPolicy, tap: Any, name: str = "lpac") -> None:
        self.policy = policy
        self.tap = tap
        self.label = name

    @property
    def name(self) -> str:  # type: ignore[override]
        return self.label

    def act(self, views: Mapping[str, Any]) -> dict[str, NDArray[np.float32]]:
        agents = list(views)
        if not agents:
            return {}
        obs = self.tap.last_obs
        missing = [a for a in agents if a not in obs]
        if missing:
            raise ValueError(f"no observation for agents {missing} (was the env reset?)")
        maps = np.stack([obs[a]["maps"] for a in agents])
        idx = [self.tap.possible_agents.index(a) for a in agents]
        pos = np.asarray(self.tap.positions)[idx]
        a = self.policy.act(maps, pos)
        return {name: a[k] for k, name in enumerate(agents)}

    def __call__(self, view: Any) -> NDArray[np.float32]:
        return self.act({view.agent: view})[view.agent]


# --------------------------------------------------------------------------- training


@dataclass
class TrainArgs:
    """Clone the clairvoyant planner into an LPAC-class policy (DAgger)."""

    scenarios: str = "lpac"
    """comma-separated sensed scenarios to collect on"""
    sizes: str | None = None
    """team sizes, comma-separated (none: each scenario's own)"""
    expert: str = "clairvoyant"
    """controller of baselines.controllers that labels the states"""
    episodes: int = 16
    """episodes per round and (scenario, size) pair"""
    dagger_rounds: int = 3
    """DAgger rounds after the expert's round 0"""
    beta: float = 0.5
    """the expert drives an agent's step with probability beta ** round"""
    every: int = 8
    """label every this many steps"""
    max_cycles: int | None = None
    """episode length (none: the scenario's)"""
    epochs: int = 2
    """passes over all data after each round"""
    final_epochs: int = 3
    """extra passes after the last round, with the learning rate decayed"""
    batch_graphs: int = 32
    """teams per gradient step"""
    learning_rate: float = 1e-3
    """Adam's step size"""
    hidden: int = 64
    """width of the GNN and the head"""
    hops: int = 3
    """message-passing rounds (communication hops)"""
    seed: int = 0
    """seed of the network's initialisation, the shuffling and the episode seeds"""
    torch_threads: int = 1
    """torch CPU threads while fitting (collection uses one: torch's threads beside the env's
    compiled kernels slow a step several times)"""
    env_kwargs: str = "{}"
    """extra env keyword arguments (JSON); observation is always 'maps'"""
    out: str = "runs/lpac"
    """output folder (model.pt, policy.json, config.json, imitation.csv)"""
    overwrite: bool = False
    """replace an existing output folder"""


def _check_train_args(a: TrainArgs) -> None:
    for name in ("episodes", "every", "epochs", "batch_graphs", "hidden", "torch_threads"):
        v = getattr(a, name)
        if v < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {v}")
    if a.dagger_rounds < 0 or a.final_epochs < 0 or a.hops < 0:
        raise ValueError(
            f"--dagger-rounds, --final-epochs and --hops must be >= 0, got "
            f"{a.dagger_rounds}, {a.final_epochs}, {a.hops}"
        )
    if not (0.0 <= a.beta <= 1.0):
        raise ValueError(f"--beta must lie in [0, 1], got {a.beta}")
    if not (math.isfinite(a.learning_rate) and a.learning_rate > 0):
        raise ValueError(f"--learning-rate must be finite and positive, got {a.learning_rate}")
    if a.max_cycles is not None and a.max_cycles < 1:
        raise ValueError(f"--max-cycles must be >= 1, got {a.max_cycles}")


@dataclass
class _Data:
    maps: list[NDArray[np.uint8]] = field(default_factory=list)  # (n, C, K, K) each
    pos: list[_F] = field(default_factory=list)
    act: list[NDArray[np.float32]] = field(default_factory=list)

    @property
    def graphs(self) -> int:
        return len(self.maps)

    @property
    def samples(self) -> int:
        return int(sum(m.shape[0] for m in self.maps))


def _episode(env, expert, policy, beta, rng, seed, every, data: _Data) -> dict[str, float]:
    """One episode: the expert labels, each agent executes the expert's action with
    probability ``beta`` (the learner's otherwise; ``policy=None``: always the expert's)."""
    obs, _ = env.reset(seed=seed)
    expert.reset(seed)
    expert.bind(env)
    step = 0
    cost = math.nan
    while env.agents:
        agents = list(env.agents)
        a_exp = expert.act(env.agent_views())
        maps = None
        if policy is not None or step % every == 0:
            maps = np.stack([obs[a]["maps"] for a in agents])
        if step % every == 0:
            data.maps.append(encode_maps(maps))
            data.pos.append(np.asarray(env.positions, dtype=np.float64).copy())
            data.act.append(np.stack([a_exp[a] for a in agents]).astype(np.float32))
        if policy is not None:
            a_l = policy.act(maps, env.positions)
            use = rng.random(len(agents)) < beta
            actions = {a: (a_exp[a] if use[k] else a_l[k]) for k, a in enumerate(agents)}
        else:
            actions = a_exp
        obs, _, _, _, infos = env.step(actions)
        cost = float(next(iter(infos.values()))["cost"]) if infos else cost
        step += 1
    return {"final_cost": cost}


def _fit(net, data: _Data, epochs: int, lr: float, batch: int, rng, log, tag: str) -> None:
    torch = _torch()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    net.train()
    # group graphs by team size so that a batch stacks
    by_n: dict[int, list[int]] = {}
    for k, m in enumerate(data.maps):
        by_n.setdefault(m.shape[0], []).append(k)
    cfg = net.cfg
    for ep in range(epochs):
        t0 = time.perf_counter()
        batches = []
        for _n, idx in by_n.items():
            perm = rng.permutation(idx)
            batches += [perm[i : i + batch] for i in range(0, len(perm), batch)]
        order = rng.permutation(len(batches))
        tot, cnt = 0.0, 0
        for b in order:
            ids = batches[b]
            maps = torch.from_numpy(decode_maps(np.stack([data.maps[k] for k in ids])))
            rel, adj = graph_inputs(np.stack([data.pos[k] for k in ids]), cfg.comm_range)
            target = torch.from_numpy(np.stack([data.act[k] for k in ids]))
            pred = net(maps, torch.from_numpy(rel), torch.from_numpy(adj))
            loss = ((pred - target) ** 2).sum(-1).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += loss.item() * len(ids)
            cnt += len(ids)
        log.append({"phase": tag, "epoch": ep, "loss": tot / max(cnt, 1),
                    "graphs": data.graphs, "seconds": round(time.perf_counter() - t0, 2)})  # fmt: skip
        print(f"  {tag} epoch {ep}: loss {tot / max(cnt, 1):.4f} "
              f"({data.graphs} teams, {time.perf_counter() - t0:.1f} s)", flush=True)  # fmt: skip
    net.eval()


def _validate(policy: LPACPolicy, env, expert, seeds: list[int]) -> list[dict[str, float]]:
    """The learner alone on fresh episodes: its final normalized cost and the expert's."""
    from baselines.rollout import rollout
    from training.evaluate import ObservationTap

    out = []
    tap = ObservationTap(env)
    ctrl = policy.controller(tap)
    for s in seeds:
        r = rollout(tap, ctrl, seed=s)
        e = rollout(env, expert, seed=s)
        out.append(
            {
                "seed": s,
                "normalized_cost_learner": float(r.cost[-1] / r.cost[0]),
                "normalized_cost_expert": float(e.cost[-1] / e.cost[0]),
            }
        )
    return out


def train(args: TrainArgs, argv: list[str] | None = None) -> Path:
    """Run DAgger as ``args`` says; write the policy and its records into ``args.out``."""
    from baselines.controllers import make_controller
    from coverage_env import voronoi_coverage_v0
    from training.cli import check_env_kwargs, check_run_dir, make_run_dir

    _check_train_args(args)
    torch = _torch()
    try:
        extra = json.loads(args.env_kwargs)
    except json.JSONDecodeError as e:
        raise ValueError(f"--env-kwargs is not valid JSON ({e}): {args.env_kwargs!r}") from None
    if not isinstance(extra, dict):
        raise ValueError(f"--env-kwargs must be a JSON object, got {args.env_kwargs!r}")
    if extra.get("observation", "maps") != "maps":
        raise ValueError(f"the LPAC policy reads observation='maps', got {extra['observation']!r}")
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    sizes = [int(x) for x in args.sizes.split(",")] if args.sizes else [None]
    pairs = []
    for sc in scenarios:
        for n in sizes:
            kw: dict[str, Any] = {"scenario": sc, **extra, "observation": "maps"}
            if n is not None:
                kw["n_agents"] = n
            if args.max_cycles is not None:
                kw["max_cycles"] = args.max_cycles
            check_env_kwargs(kw)
            env = voronoi_coverage_v0.parallel_env(**kw)
            if not env.task.knowledge.sensed:
                raise ValueError(f"scenario {sc!r} is not sensed (knowledge='sensed' needed)")
            pairs.append((kw, env))
    r0 = pairs[0][1].task.knowledge.communication_range
    if r0 is None:
        raise ValueError("the LPAC policy needs a communication_range")
    for _, env in pairs:
        if env.task.knowledge.communication_range != r0:
            raise ValueError("every scenario must share one communication_range")
    out = Path(args.out)
    run = check_run_dir(str(out.parent), out.name, args.overwrite)
    expert = make_controller(args.expert)
    torch.manual_seed(args.seed)
    k_map = pairs[0][1].observation_space(pairs[0][1].possible_agents[0])["maps"].shape
    cfg = LPACConfig(
        channels=int(k_map[0]), map_size=int(k_map[1]), hidden=args.hidden, hops=args.hops,
        comm_range=float(r0),
    )  # fmt: skip
    policy = LPACPolicy(cfg)
    rng = np.random.default_rng(args.seed)
    data = _Data()
    log: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    t_collect = t_fit = 0.0
    base = 10**6 * (args.seed + 1)
    k_ep = 0
    for rnd in range(args.dagger_rounds + 1):
        t0 = time.perf_counter()
        beta = args.beta**rnd
        torch.set_num_threads(1)  # the env's compiled kernels run beside the learner's act
        costs = []
        for _kw, env in pairs:
            for _ in range(args.episodes):
                res = _episode(
                    env, expert, policy if rnd else None, beta, rng, base + k_ep, args.every, data
                )
                costs.append(res["final_cost"])
                k_ep += 1
        t_collect += time.perf_counter() - t0
        print(f"round {rnd}: {data.graphs} teams, {data.samples} agent samples "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
        t0 = time.perf_counter()
        torch.set_num_threads(args.torch_threads)
        _fit(policy.net, data, args.epochs, args.learning_rate, args.batch_graphs, rng, log,
             f"round {rnd}")  # fmt: skip
        t_fit += time.perf_counter() - t0
    if args.final_epochs:
        t0 = time.perf_counter()
        _fit(policy.net, data, args.final_epochs, args.learning_rate * 0.2, args.batch_graphs,
             rng, log, "final")  # fmt: skip
        t_fit += time.perf_counter() - t0
    wall = time.perf_counter() - t_start
    make_run_dir(run, args.overwrite)
    policy.save(run)
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    val_env = voronoi_coverage_v0.parallel_env(**pairs[0][0])
    val = _validate(policy, val_env, expert, [base + 900_000 + k for k in range(3)])
    t_val = time.perf_counter() - t0
    cmd = "python -m training.imitate --policy lpac " + shlex.join(
        argv if argv is not None else sys.argv[1:]
    )
    cfg_out = {
        "policy": "lpac",
        "command": cmd,
        "args": asdict(args),
        "env_kwargs": pairs[0][0],
        "sizes": [env.max_num_agents for _, env in pairs],
        "network": {**asdict(cfg), "cnn": list(cfg.cnn)},
        "parameters": int(sum(p.numel() for p in policy.net.parameters())),
        "samples": data.samples,
        "teams": data.graphs,
        "episodes": k_ep,
        "wall_time_s": round(wall, 1),
        "collect_s": round(t_collect, 1),
        "fit_s": round(t_fit, 1),
        "samples_per_s": round(
            data.samples
            * (args.epochs * (args.dagger_rounds + 1) + args.final_epochs)
            / max(t_fit, 1e-9),
            1,
        ),  # fmt: skip
        "validation": val,
        "validation_s": round(t_val, 1),
        "machine": {
            "python": platform.python_version(),
            "torch": torch.__version__,
            "threads": args.torch_threads,
        },  # fmt: skip
    }
    (run / "config.json").write_text(json.dumps(cfg_out, indent=2, default=str))
    with open(run / "imitation.csv", "w") as fh:
        fh.write("phase,epoch,loss,teams,seconds\n")
        for row in log:
            fh.write(f"{row['phase']},{row['epoch']},{row['loss']:.6g},{row['graphs']},"
                     f"{row['seconds']}\n")  # fmt: skip
    return run


def main(argv: list[str] | None = None) -> Path:
    from training.cli import parse_args, usage_error

    args = parse_args(TrainArgs, argv)
    try:
        out = train(args, argv)
    except ValueError as e:
        usage_error(TrainArgs, e)
    cfg = json.loads((out / "config.json").read_text())
    print(
        f"saved {out / 'model.pt'} ({cfg['samples']} agent samples, {cfg['wall_time_s']} s: "
        f"collect {cfg['collect_s']} s, fit {cfg['fit_s']} s, {cfg['samples_per_s']} samples/s)"
    )
    for v in cfg["validation"]:
        print(
            f"  seed {v['seed']}: normalized cost {v['normalized_cost_learner']:.3f} "
            f"(expert {v['normalized_cost_expert']:.3f})"
        )
    return out


if __name__ == "__main__":
    main()
