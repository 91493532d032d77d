"""A policy invariant to the order and the number of neighbours, for SB3 PPO.

:class:`CoverageSetExtractor` is a stable-baselines3 ``BaseFeaturesExtractor`` that reads
the env's flat per-agent observation, cuts it apart with
:func:`coverage_env.observations.observation_layout` and treats the variable-size parts
as sets:

- every **edge** of the agent's own cell (vertex j, vertex j + 1 and their cross product,
  the shoelace term) is embedded by one shared MLP, and the edges are pooled (masked sum,
  masked max and masked attention);
- every **Voronoi neighbour** (p_j - p_i and its length) is embedded by another shared MLP
  and pooled the same way;
- the agent's **own** features (position in Q, velocity or heading, density patch, the
  centroid of its cell polygon computed from the vertices, i.e. the cell's centroid under
  a uniform density, and the cell's mass and centroid offset when the observation has
  them) go through an MLP whose output is also the query of both attention pools.

Padded entries (mask 0) never reach a pool, so the output does not depend on them, nor on
the order of the neighbours, nor on a cyclic shift of the cell's vertices; a team of 64
agents is read exactly like a team of 8.

Scale. The env's v0 observation divides lengths by the diameter D of Q, so at large n
everything an agent sees is small. The extractor divides every relative length by the
agent's own **local scale** ``s = sqrt(area(own cell))`` (computed from the observed
vertices, in the observation's length unit) before the MLPs, so their inputs are of order
one at every n and on every domain. Commands, however, are absolute (Lloyd's is
``k (C - p) / v_max``, proportional to the cell's size for a given shape), so the
features handed to the action head are

    [g * (polygon centroid, centroid offset, velocity), g * s * trunk(z)]

(z: the concatenated embeddings; g = ``output_gain``, 10 by default, which makes the head's
weights for a Lloyd-like command of order one). Every feature of the actor is proportional
to the cell's size (velocity aside): a team 4 times denser gets commands half as large for
the same configuration shape, so an error the policy makes at a centroidal configuration
shrinks with the cells instead of staying fixed (a fixed action error costs a share of
H_V that grows like n). The linear action head of SB3 (``net_arch`` with no policy layers,
:func:`attention_policy_kwargs`) can then reproduce Lloyd's command exactly in the
unsaturated range, and :class:`SetActorCriticPolicy` saturates the mean action to the unit
disk, as the env saturates commands, so large commands keep their direction.

Usage
-----
>>> from stable_baselines3 import PPO
>>> from training.policies import SetActorCriticPolicy, attention_policy_kwargs
>>> kwargs = attention_policy_kwargs(env.config.observation)          # doctest: +SKIP
>>> model = PPO(SetActorCriticPolicy, venv, policy_kwargs=kwargs)     # doctest: +SKIP

The policy is an SB3 ``ActorCriticPolicy`` (mean action saturated) with this extractor, so
``PPO.save`` / ``PPO.load`` work unchanged (this module must be importable where the model
is loaded).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.distributions import DiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from coverage_env.observations import ObservationConfig, observation_layout, observation_size

__all__ = [
    "CoverageSetExtractor",
    "SetActorCriticPolicy",
    "saturate",
    "attention_policy_kwargs",
    "observation_config_kwargs",
    "POOLINGS",
]

POOLINGS = ("attention", "mean")
"""Set poolings: ``attention`` (masked sum, max and attention) or ``mean`` (masked mean
and max only)."""

_OBS_FIELDS = (
    "max_vertices",
    "max_neighbors",
    "patch_size",
    "patch_extent",
    "include_mass_centroid",
    "dynamics",
    "density_known",
)
_NOT_OWN = ("position", "cell", "cell_mask", "neighbors", "neighbor_mask", "mass", "centroid")
_MIN_SCALE = 1e-4  # local scale floor (units of D): a degenerate cell never divides by 0
_NEG = -1e9


def observation_config_kwargs(cfg: ObservationConfig) -> dict[str, Any]:
    """The fields of ``cfg`` the extractor needs, as plain (picklable) keyword arguments."""
    if not isinstance(cfg, ObservationConfig):
        raise ValueError(f"expected an ObservationConfig, got {cfg!r}")
    return {k: getattr(cfg, k) for k in _OBS_FIELDS}


def _mlp(sizes: list[int], out_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if out_act or i < len(sizes) - 2:
            layers.append(nn.SiLU())
    return nn.Sequential(*layers)


class _SetPool(nn.Module):
    """Masked pooling of a set of embeddings (B, m, E) with mask (B, m) given a query
    (B, Q). Empty sets pool to zeros; masked entries have no influence."""

    def __init__(self, embed: int, query: int, heads: int, pooling: str) -> None:
        super().__init__()
        self.pooling = pooling
        self.heads = heads
        self.out_dim = 2 * embed if pooling == "mean" else 3 * embed
        if pooling == "attention":
            if embed % heads:
                raise ValueError(f"embed_dim {embed} must be a multiple of heads {heads}")
            self.q = nn.Linear(query, embed)

    def forward(self, e: torch.Tensor, mask: torch.Tensor, query: torch.Tensor) -> torch.Tensor:
        b, m, d = e.shape
        w = mask.unsqueeze(-1)  # (B, m, 1), 0 or 1
        e = e * w  # padded rows are exactly zero from here on
        count = w.sum(dim=1)  # (B, 1)
        nonempty = (count > 0).to(e.dtype)
        total = e.sum(dim=1)
        mx = e.masked_fill(w == 0, _NEG).amax(dim=1) * nonempty
        if m == 0:
            mx = torch.zeros(b, d, dtype=e.dtype, device=e.device)
        if self.pooling == "mean":
            return torch.cat([total / count.clamp(min=1.0), mx], dim=-1)
        h, dh = self.heads, d // self.heads
        q = self.q(query).view(b, 1, h, dh)
        k = v = e.view(b, m, h, dh)  # keys and values are the embeddings themselves
        logits = (q * k).sum(-1) / float(np.sqrt(dh))  # (B, m, h)
        logits = logits.masked_fill(w == 0, _NEG)
        att = torch.softmax(logits, dim=1) * w  # zero weight on padding; all-zero if empty
        pooled = (att.unsqueeze(-1) * v).sum(dim=1).reshape(b, d)
        # the sum is divided by a constant (not the count) so it can count
        return torch.cat([total / 8.0, mx, pooled], dim=-1)


class CoverageSetExtractor(BaseFeaturesExtractor):
    """Features of one agent's flat observation, invariant to neighbour order and count.

    Parameters
    ----------
    observation_space : the env's flat per-agent ``Box`` (its length must match the layout).
    max_vertices, max_neighbors, patch_size, patch_extent, include_mass_centroid,
    dynamics, density_known : the env's observation configuration (see
        :class:`coverage_env.observations.ObservationConfig`;
        :func:`observation_config_kwargs` extracts them from ``env.config.observation``).
    embed_dim : width of the per-element embeddings and of the trunk.
    hidden : hidden width of the MLPs.
    heads : attention heads (``embed_dim`` must be a multiple).
    pooling : ``"attention"`` or ``"mean"`` (:data:`POOLINGS`).
    output_gain : g, the factor on the raw and the size-scaled features (see the module
        docstring); it makes the action head's weights of a Lloyd-like command of order one
        (Lloyd's action is about 10 times the observed centroid offset on the scenarios).
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        *,
        max_vertices: int = 12,
        max_neighbors: int = 8,
        patch_size: int = 5,
        patch_extent: float = 0.15,
        include_mass_centroid: bool = False,
        dynamics: str = "single_integrator",
        density_known: bool = False,
        embed_dim: int = 32,
        hidden: int = 64,
        heads: int = 4,
        pooling: str = "attention",
        output_gain: float = 10.0,
    ) -> None:
        cfg = ObservationConfig(
            max_vertices=max_vertices,
            max_neighbors=max_neighbors,
            patch_size=patch_size,
            patch_extent=patch_extent,
            include_mass_centroid=include_mass_centroid,
            dynamics=dynamics,
            density_known=bool(density_known),
        )
        if pooling not in POOLINGS:
            raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")
        if not (isinstance(output_gain, (int, float)) and np.isfinite(output_gain)):
            raise ValueError(f"output_gain must be a finite number, got {output_gain!r}")
        if output_gain <= 0:
            raise ValueError(f"output_gain must be positive, got {output_gain!r}")
        self_gain = float(output_gain)
        for name, v in (("embed_dim", embed_dim), ("hidden", hidden), ("heads", heads)):
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        shape = getattr(observation_space, "shape", None)
        if shape != (observation_size(cfg),):
            raise ValueError(
                f"the observation space has shape {shape}, the observation layout of {cfg} "
                f"has length {observation_size(cfg)} (pass the env's observation options)"
            )
        lay = observation_layout(cfg)
        width = {k: s.stop - s.start for k, s in lay.items()}
        # the agent's own blocks, in layout order: every block but the sets (cell,
        # neighbours), the position and the mass and centroid (scaled apart)
        self.own_blocks = tuple(k for k in lay if k not in _NOT_OWN)
        self.raw_blocks = tuple(k for k in ("velocity", "centroid") if k in lay)
        n_raw = 2 + sum(width[k] for k in self.raw_blocks)
        features_dim = n_raw + embed_dim
        super().__init__(observation_space, features_dim)
        self.cfg = cfg
        self.output_gain = self_gain
        self.slices = {k: (s.start, s.stop) for k, s in lay.items()}
        self.n_vertices = lay["cell_mask"].stop - lay["cell_mask"].start
        self.n_neighbors = lay["neighbor_mask"].stop - lay["neighbor_mask"].start
        # position, polygon centroid / s, the own blocks, then mass / s^2 and centroid / s
        own_in = width["position"] + 2 + sum(width[k] for k in self.own_blocks)
        own_in += sum(width[k] for k in ("mass", "centroid") if k in lay)
        self.own = _mlp([own_in, hidden, embed_dim])
        self.edge = _mlp([7, embed_dim, embed_dim])
        self.nbr = _mlp([3, embed_dim, embed_dim])
        self.cell_pool = _SetPool(embed_dim, embed_dim, heads, pooling)
        self.nbr_pool = _SetPool(embed_dim, embed_dim, heads, pooling)
        z = embed_dim + self.cell_pool.out_dim + self.nbr_pool.out_dim
        self.trunk = _mlp([z, hidden, embed_dim])

    def _block(self, obs: torch.Tensor, name: str) -> torch.Tensor:
        a, b = self.slices[name]
        return obs[:, a:b]

    def local_scale(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, 1) sqrt of the area of the agent's own cell (units of D), from its vertices."""
        return self._geometry(obs.float())[4]

    def _geometry(
        self, obs: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Cell vertices (B, V, 2), next vertices, shoelace cross products (B, V), vertex
        mask (B, V) and the local scale s (B, 1)."""
        verts, mask = self._cell(obs)
        nxt = self._next(verts, mask)
        cross = (verts[..., 0] * nxt[..., 1] - nxt[..., 0] * verts[..., 1]) * mask
        area = 0.5 * cross.sum(dim=1, keepdim=True)
        return verts, nxt, cross, mask, area.clamp(min=_MIN_SCALE**2).sqrt()

    def _cell(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        verts = self._block(obs, "cell").reshape(-1, self.n_vertices, 2)
        mask = (self._block(obs, "cell_mask") > 0.5).to(obs.dtype)
        return verts * mask.unsqueeze(-1), mask

    def _next(self, verts: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Vertex j + 1 (cyclically, over the real vertices: masks are prefixes)."""
        count = mask.sum(dim=1, keepdim=True).clamp(min=1.0).long()  # (B, 1)
        idx = torch.arange(self.n_vertices, device=verts.device).unsqueeze(0)
        nxt = torch.remainder(idx + 1, count)  # (B, V)
        return torch.gather(verts, 1, nxt.unsqueeze(-1).expand(-1, -1, 2))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        obs = obs.float()
        verts, nxt, cross, cmask, s = self._geometry(obs)
        s3 = s.unsqueeze(-1)
        vn, nn_ = verts / s3, nxt / s3
        edge_in = torch.cat(
            [
                vn,
                nn_,
                (cross / s**2).unsqueeze(-1),
                vn.norm(dim=-1, keepdim=True),
                (nn_ - vn).norm(dim=-1, keepdim=True),
            ],
            dim=-1,
        )
        nb = self._block(obs, "neighbors").reshape(-1, self.n_neighbors, 2) / s3
        nmask = (self._block(obs, "neighbor_mask") > 0.5).to(obs.dtype)
        nb = nb * nmask.unsqueeze(-1)
        nb_in = torch.cat([nb, nb.norm(dim=-1, keepdim=True)], dim=-1)

        # the centroid of the cell polygon (the cell's centroid under a uniform density),
        # relative to p_i: sum_j (v_j + v_j+1) cross_j / (3 sum_j cross_j)
        area2 = cross.sum(dim=1, keepdim=True).clamp(min=2 * _MIN_SCALE**2)
        poly = ((verts + nxt) * cross.unsqueeze(-1)).sum(dim=1) / (3.0 * area2)
        raw = [poly] + [self._block(obs, k) for k in self.raw_blocks]
        # own blocks: velocity or heading, density patch, where it was sensed (partial
        # knowledge), and any other block of the layout
        own = [self._block(obs, "position"), poly / s]
        own += [self._block(obs, k) for k in self.own_blocks]
        if "mass" in self.slices:
            # mass share times n is O(1) for a fair partition; n ~ 1 / s^2 (area share)
            own.append(self._block(obs, "mass") / s**2)
        if "centroid" in self.slices:
            own.append(self._block(obs, "centroid") / s)
        h_own = self.own(torch.cat(own, dim=-1))
        e_cell = self.edge(edge_in)
        e_nbr = self.nbr(nb_in)
        z = torch.cat(
            [h_own, self.cell_pool(e_cell, cmask, h_own), self.nbr_pool(e_nbr, nmask, h_own)],
            dim=-1,
        )
        t = self.trunk(z)
        g = self.output_gain
        return torch.cat([g * torch.cat(raw, dim=-1), (g * s) * t], dim=-1)


def saturate(mean: torch.Tensor) -> torch.Tensor:
    """Scale rows of norm > 1 back to the unit disk (the env's saturation of commands)."""
    return mean / mean.norm(dim=-1, keepdim=True).clamp(min=1.0)


class SetActorCriticPolicy(ActorCriticPolicy):
    """SB3 ``ActorCriticPolicy`` whose Gaussian mean is saturated to the unit disk.

    The env saturates a command to ``||u|| <= u_max`` after clipping each action component
    to [-1, 1]; a mean inside the disk is applied exactly as it is, and a larger one keeps
    its direction (clipping the components first would turn it). Use it with
    :func:`attention_policy_kwargs` (``PPO(SetActorCriticPolicy, venv, policy_kwargs=...)``).
    """

    def _get_action_dist_from_latent(self, latent_pi: torch.Tensor):  # type: ignore[override]
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise ValueError("SetActorCriticPolicy needs a continuous (Box) action space")
        mean = saturate(self.action_net(latent_pi))
        return self.action_dist.proba_distribution(mean, self.log_std)


def attention_policy_kwargs(
    cfg: ObservationConfig,
    *,
    embed_dim: int = 32,
    hidden: int = 64,
    heads: int = 4,
    pooling: str = "attention",
    output_gain: float = 10.0,
    value_arch: tuple[int, ...] = (64, 64),
    log_std_init: float = -0.5,
    share_features_extractor: bool = False,
) -> dict[str, Any]:
    """``policy_kwargs`` for SB3 ``PPO("MlpPolicy", ...)`` with :class:`CoverageSetExtractor`.

    The action head is linear on the extractor's features (no policy layers: the trunk is
    in the extractor); the value head has ``value_arch`` hidden layers. By default the
    critic has its own extractor (``share_features_extractor=False``): fitting values
    through shared features measurably degraded the cloned actor (training/RESULTS.md).
    """
    if pooling not in POOLINGS:
        raise ValueError(f"pooling must be one of {POOLINGS}, got {pooling!r}")
    return {
        "features_extractor_class": CoverageSetExtractor,
        "features_extractor_kwargs": {
            **observation_config_kwargs(cfg),
            "embed_dim": int(embed_dim),
            "hidden": int(hidden),
            "heads": int(heads),
            "pooling": pooling,
            "output_gain": float(output_gain),
        },
        "net_arch": {"pi": [], "vf": [int(v) for v in value_arch]},
        "log_std_init": float(log_std_init),
        "activation_fn": nn.Tanh,
        "share_features_extractor": bool(share_features_extractor),
    }
