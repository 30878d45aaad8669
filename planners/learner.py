"""PlannerLearner: double DQN over pixels for :class:`HiDePlanner`, and its replay buffer.

Per update (batch of planner transitions s = (grid, goal, pos) → a pixel → s' = (grid, goal, pos')):

* ``Q(s, a) = H · (m_s(a) · (1 + V(a)) − 1)`` with the online planner (V depends on (grid, goal)
  only, so one value map per distinct (grid, goal) pair in the batch serves s and s');
* ``a' = argmax`` of the online Q at s' (double DQN), evaluated by the target planner (its own value
  map and window): ``y = clip(r + γ(1 − done) Q_target(s', a'), −H, 0)``;
* loss = MSE(Q, y) (the soft mask carries this error into Σ), plus with ``window_loss`` =
  ``likelihood``/``both`` the negative log-likelihood of the displacement the controller actually
  achieved (``achieved_disp``, pixels, relative to the start position) under N(0, Σ(s)) — with
  ``likelihood`` alone Σ is detached from the Bellman term; with ``frozen`` the window gets no gradient at all
  (a window fitted beforehand, e.g. to the controller's probes by ``scripts/learn_window_probes.py``, stays as
  it is);
* with a learned reachability map (``PlannerConfig.reach_map``): ``m_s(a)`` is multiplied by ``r(s, a)``
  (detached in the Bellman term), and ``reach_weight`` × the binary cross-entropy of ``r(s, a)`` against the
  ``reached`` label (1: the controller got to pixel a from s within H steps; 0: it missed; NaN: unknown);
* Adam on all planner parameters, then a Polyak update of the target after every step.

Checkpoints are flat ``dict[str, Tensor]`` (safetensors-ready, nothing pickled).
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Any, Literal, get_args

import numpy as np
import torch
import torch.nn.functional as F

from hide.configs import config_from_dict
from hide.planners.planner import HiDePlanner

WindowLoss = Literal["bellman", "likelihood", "both", "frozen"]


@dataclass(frozen=True)
class PlannerLearnerConfig:
    lr: float = 1e-3
    gamma: float = 0.98
    tau: float = 0.05
    batch_size: int = 1024
    window_loss: WindowLoss = "bellman"
    likelihood_weight: float = 1.0
    min_buffer: int = 250
    """Transitions the buffer should hold before updates start (the reference's 250)."""
    dedup: bool = True
    """Compute one value map per distinct (grid id, goal) pair of a batch (exact; V ignores the pose)."""
    reach_weight: float = 1.0
    """Weight of the reachability map's cross-entropy (only planners with ``reach_map``)."""

    def __post_init__(self) -> None:
        if self.window_loss not in get_args(WindowLoss):
            raise ValueError(f"window_loss must be bellman, likelihood, both or frozen, got {self.window_loss!r}")
        if not (0 < self.tau <= 1 and 0 <= self.gamma <= 1 and self.lr > 0 and self.batch_size > 0):
            raise ValueError(f"bad learner config: {self}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlannerLearnerConfig:
        """Rebuild from :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        return config_from_dict(cls, data)


_REQUIRED = ("goal_rc", "pos_rc", "action_rc", "reward", "next_pos_rc", "done")


class PlannerLearner:
    """Double DQN for a :class:`HiDePlanner` (the planner is trained in place)."""

    def __init__(self, planner: HiDePlanner, config: PlannerLearnerConfig | None = None) -> None:
        self.planner = planner
        self.config = config or PlannerLearnerConfig()
        self.target = copy.deepcopy(planner)
        for prm in self.target.parameters():
            prm.requires_grad_(False)
        self.optimizer = torch.optim.Adam(planner.parameters(), lr=self.config.lr)
        self.updates = 0

    # ---- one update -------------------------------------------------------------------------------

    def _grids(self, batch: dict[str, torch.Tensor]
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(unique grids (U,H,W), unique goals (U,2), inverse (B,)) and per-sample grids (B,H,W) — or one rank
        up for voxel grids ((U,D,H,W), goals (U,3))."""
        goal = batch["goal_rc"].long()
        if "grids" in batch and "grid_id" in batch and self.config.dedup:
            table, gid = batch["grids"].float(), batch["grid_id"].long()
            dims = table.shape[1:]
            n = math.prod(dims)
            key = gid * n + _ravel(goal, dims)
            uniq, inv = torch.unique(key, return_inverse=True)
            return table[uniq // n], _unravel(uniq % n, dims), inv, table[gid]
        if "grids" in batch and "grid_id" in batch:
            grid = batch["grids"].float()[batch["grid_id"].long()]
        elif "grid" in batch:
            grid = batch["grid"].float()
        else:
            raise KeyError("batch needs 'grid' (B,H,W) or 'grids' (G,H,W) + 'grid_id' (B,)")
        return grid, goal, torch.arange(grid.shape[0], device=grid.device), grid

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One gradient step on a batch (see module docstring for the keys); returns metrics."""
        missing = [k for k in _REQUIRED if k not in batch]
        if missing:
            raise KeyError(f"planner batch is missing {missing}")
        cfg, hz = self.config, float(self.planner.config.horizon)
        ugrid, ugoal, inv, grid = self._grids(batch)
        gidx = inv  # row of each sample's grid in ugrid
        b, dims = grid.shape[0], tuple(grid.shape[1:])
        pos, npos = batch["pos_rc"].float(), batch["next_pos_rc"].float()
        act = batch["action_rc"].long()
        if ((act < 0) | (act >= torch.tensor(dims))).any():
            raise ValueError(f"action_rc outside the {'×'.join(map(str, dims))} grid")
        at = tuple(act.unbind(1))  # the action's index per grid axis
        reward, done = batch["reward"].float(), batch["done"].float()
        bi = torch.arange(b, device=grid.device)

        value_u = self.planner.value_map(ugrid, ugoal)                          # (U,H,W), grad
        v_det = value_u.detach()[inv]                                           # (B,H,W)
        win_s = self.planner.attention.params(v_det, grid, pos)
        detach = win_s is not None and cfg.window_loss in ("likelihood", "frozen")
        bell_params = win_s.detach() if detach else win_s
        m_a = self.planner.attention.mask_at(bell_params, pos, act)
        visible = self.planner.visibility(grid, pos)
        if visible is not None:  # a subgoal out of sight is out of the window (see hide.planners.visibility)
            m_a = m_a * visible[(bi, *at)]
        log_r = None
        reach_map = getattr(self.planner.config, "reach_map", False)  # the 2-D planner's option
        if reach_map:  # learned reachability: trained by its own loss below
            log_q_u = self.planner.reachability.log_passability(ugrid)
            log_r = self.planner.reachability.at(grid, pos, act, log_q_u[gidx])
            m_a = m_a * log_r.detach().exp()
        # index the unique maps directly: the backward scatters into (U,H,W), not a (B,H,W) copy
        q = hz * (m_a * (1.0 + value_u[(inv, *at)]) - 1.0)

        with torch.no_grad():
            reach_kw = {} if log_r is None else {"log_q": log_q_u.detach()[gidx]}
            on_next = self.planner.window(grid, v_det, npos, **reach_kw)
            a_next = self.planner.argmax_pixel(self.planner.q_from(v_det, on_next.mask), grid)
            at_next = tuple(a_next.unbind(1))
            v_tgt = self.target.value_map(ugrid, ugoal)[inv]
            tgt_params = self.target.attention.params(v_tgt, grid, npos)
            m_next = self.target.attention.mask_at(tgt_params, npos, a_next)
            visible_next = self.planner.visibility(grid, npos)
            if visible_next is not None:
                m_next = m_next * visible_next[(bi, *at_next)]
            if reach_map:
                log_q_t = self.target.reachability.log_passability(ugrid)[gidx]
                m_next = m_next * self.target.reachability.at(grid, npos, a_next, log_q_t).exp()
            q_next = hz * (m_next * (1.0 + v_tgt[(bi, *at_next)]) - 1.0)
            y = (reward + (1.0 - done) * cfg.gamma * q_next).clamp(-hz, 0.0)

        loss_bellman = F.mse_loss(q, y)
        loss = loss_bellman
        metrics: dict[str, float] = {}
        if cfg.window_loss in ("likelihood", "both") and win_s is not None:
            if "achieved_disp" not in batch:
                raise KeyError(f"window_loss={cfg.window_loss!r} needs 'achieved_disp' (B,2) px in the batch")
            disp = batch["achieved_disp"].float()
            ok = torch.isfinite(disp).all(1)
            if ok.any():
                nll = win_s.nll(torch.where(ok[:, None], disp, torch.zeros_like(disp)))[ok].mean()
                loss = loss + cfg.likelihood_weight * nll
                metrics["nll"] = float(nll.detach())

        if log_r is not None and "reached" in batch:
            label = batch["reached"].float()
            known = torch.isfinite(label)
            if known.any():
                reached = label[known]
                bce = self.planner.reachability.cross_entropy(log_r[known], reached)
                loss = loss + cfg.reach_weight * bce
                metrics["reach_bce"] = float(bce.detach())
                metrics["reach_pos"] = float(reached.mean())

        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self._polyak()
        self.updates += 1
        metrics.update(loss=float(loss.detach()), bellman=float(loss_bellman.detach()), q_mean=float(q.detach().mean()),
                       target_mean=float(y.mean()))
        if win_s is not None and hasattr(win_s, "chol"):  # the 3-D window: Σ's mean diagonal
            metrics.update(sigma=float(torch.diagonal(win_s.chol.detach(), dim1=-2, dim2=-1).mean()))
        elif win_s is not None:
            metrics.update(sigma_row=float(win_s.sigma_row.detach().mean()),
                           sigma_col=float(win_s.sigma_col.detach().mean()), rho=float(win_s.rho.detach().mean()))
        return metrics

    @torch.no_grad()
    def _polyak(self) -> None:
        tau = self.config.tau
        for tp, p in zip(self.target.parameters(), self.planner.parameters(), strict=True):
            tp.mul_(1.0 - tau).add_(p, alpha=tau)

    # ---- checkpoints ------------------------------------------------------------------------------

    def checkpoint_tensors(self) -> dict[str, torch.Tensor]:
        """Online + target weights and the flattened Adam state, as named tensors (no pickle)."""
        out: dict[str, torch.Tensor] = {}
        for k, v in self.planner.state_dict().items():
            out[f"online.{k}"] = v.detach().clone()
        for k, v in self.target.state_dict().items():
            out[f"target.{k}"] = v.detach().clone()
        for idx, st in self.optimizer.state_dict()["state"].items():
            for name, val in st.items():
                t = val.detach().clone() if torch.is_tensor(val) else torch.tensor(val)
                out[f"adam.{idx}.{name}"] = t
        out["learner.updates"] = torch.tensor(self.updates, dtype=torch.int64)
        return out

    def load_checkpoint_tensors(self, tensors: dict[str, torch.Tensor]) -> None:
        """Restore from :meth:`checkpoint_tensors` output (strict: missing/unexpected keys raise)."""
        online = {k[7:]: v for k, v in tensors.items() if k.startswith("online.")}
        target = {k[7:]: v for k, v in tensors.items() if k.startswith("target.")}
        self.planner.load_state_dict(online, strict=True)
        self.target.load_state_dict(target, strict=True)
        state: dict[int, dict[str, torch.Tensor]] = {}
        for k, v in tensors.items():
            if k.startswith("adam."):
                _, idx, name = k.split(".", 2)
                state.setdefault(int(idx), {})[name] = v.clone()
        n_params = len(list(self.planner.parameters()))
        if any(i >= n_params for i in state):
            raise ValueError(f"checkpoint has Adam state for {max(state) + 1} params, planner has {n_params}")
        groups = self.optimizer.state_dict()["param_groups"]
        self.optimizer.load_state_dict({"state": state, "param_groups": groups})
        unexpected = [k for k in tensors if not k.startswith(("online.", "target.", "adam.", "learner."))]
        if unexpected:
            raise ValueError(f"unexpected checkpoint keys: {unexpected[:5]}")
        self.updates = int(tensors["learner.updates"]) if "learner.updates" in tensors else 0


def replay_fields(rank: int) -> dict[str, tuple[tuple[int, ...], Any]]:
    """The columns of a :class:`PlannerReplay` over grids of ``rank`` axes (2: images, 3: voxels)."""
    return {
        "grid_id": ((), np.int64), "goal_rc": ((rank,), np.int64), "pos_rc": ((rank,), np.float32),
        "action_rc": ((rank,), np.int64), "reward": ((), np.float32), "next_pos_rc": ((rank,), np.float32),
        "done": ((), np.float32), "achieved_disp": ((rank,), np.float32), "reached": ((), np.float32),
    }


def _ravel(index: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
    """Flat indices of (B, rank) grid indices in a grid of ``dims`` (row-major)."""
    flat = index[:, 0]
    for axis in range(1, len(dims)):
        flat = flat * dims[axis] + index[:, axis]
    return flat


def _unravel(flat: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
    """(B, rank) grid indices of flat indices (the inverse of :func:`_ravel`)."""
    out = []
    for n in reversed(dims[1:]):
        out.append(flat % n)
        flat = flat // n
    return torch.stack([flat, *reversed(out)], 1)


class PlannerReplay:
    """Ring buffer of planner transitions; grids are stored once in a table and referenced by id.

    All grids share one shape (a batch needs one), fixed by the first grid added; ``rank`` is their number of
    axes (2: the mazes' images; 3: voxel maps, then every ``*_rc`` column holds 3 indices).
    ``achieved_disp`` (px, the displacement the controller achieved from the start position) is NaN
    where unknown; the likelihood loss skips those rows. ``reached`` (1 / 0: the controller did / did not
    get to the action pixel from the start position within H steps) is NaN where unknown (and in buffers
    checkpointed before the field existed); the reachability loss skips those rows.
    """

    FIELDS: dict[str, tuple[tuple[int, ...], Any]] = replay_fields(2)

    def __init__(self, capacity: int, rank: int = 2) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        if rank not in (2, 3):
            raise ValueError(f"rank must be 2 or 3, got {rank}")
        self.capacity, self.rank = capacity, rank
        self.fields = replay_fields(rank)
        self.data = {k: np.zeros((capacity, *shape), dtype) for k, (shape, dtype) in self.fields.items()}
        self.size = 0
        self.ptr = 0
        self._grids: list[np.ndarray] = []
        self._grid_index: dict[bytes, int] = {}
        self._table: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.size

    @property
    def grid_shape(self) -> tuple[int, int] | None:
        return tuple(self._grids[0].shape) if self._grids else None  # type: ignore[return-value]

    def add_grid(self, grid: np.ndarray) -> int:
        """Id of ``grid`` in the table (added once; identical grids share an id)."""
        g = np.ascontiguousarray(grid, dtype=np.float32)
        if g.ndim != self.rank:
            raise ValueError(f"grid must have {self.rank} axes, got shape {g.shape}")
        if self._grids and g.shape != self._grids[0].shape:
            raise ValueError(f"grid shape {g.shape} differs from the buffer's {self._grids[0].shape}")
        key = g.tobytes()
        if key not in self._grid_index:
            self._grid_index[key] = len(self._grids)
            self._grids.append(g)
            self._table = None
        return self._grid_index[key]

    def add(self, grid: np.ndarray | int, goal_rc, pos_rc, action_rc, reward: float, next_pos_rc,
            done: bool, achieved_disp=None, reached: bool | None = None) -> None:
        """Store one transition; ``grid`` is an occupancy image or an id from :meth:`add_grid`."""
        gid = grid if isinstance(grid, (int, np.integer)) else self.add_grid(grid)
        if not 0 <= gid < len(self._grids):
            raise ValueError(f"unknown grid id {gid} (table holds {len(self._grids)})")
        i = self.ptr
        row = {"grid_id": gid, "goal_rc": goal_rc, "pos_rc": pos_rc, "action_rc": action_rc, "reward": reward,
               "next_pos_rc": next_pos_rc, "done": float(done),
               "achieved_disp": (np.nan,) * self.rank if achieved_disp is None else achieved_disp,
               "reached": np.nan if reached is None else float(reached)}
        for k, v in row.items():
            self.data[k][i] = v
        self.ptr = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def table(self) -> torch.Tensor:
        """(G, H, W) float32 grid table."""
        if self._table is None:
            self._table = torch.from_numpy(np.stack(self._grids)) if self._grids else torch.zeros(0, 0, 0)
        return self._table

    def sample(self, n: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """``n`` transitions uniformly with replacement, as tensors plus the grid table ``grids``."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty PlannerReplay")
        idx = rng.integers(0, self.size, size=n)
        out = {k: torch.from_numpy(v[idx]) for k, v in self.data.items()}
        out["grids"] = self.table()
        return out

    def state_tensors(self) -> dict[str, torch.Tensor]:
        """Tensors only (for safetensors): the used rows, the grid table and (size, ptr)."""
        out = {f"data.{k}": torch.from_numpy(v[: self.size].copy()) for k, v in self.data.items()}
        out["grids"] = self.table().clone()
        out["meta"] = torch.tensor([self.size, self.ptr, self.capacity], dtype=torch.int64)
        return out

    def load_state_tensors(self, d: dict[str, torch.Tensor]) -> None:
        size, ptr, capacity = (int(x) for x in d["meta"])
        if capacity != self.capacity:
            raise ValueError(f"checkpoint capacity {capacity} != buffer capacity {self.capacity}")
        for k in self.fields:
            if k == "reached" and f"data.{k}" not in d:  # checkpointed before the field existed
                self.data[k][:size] = np.nan
                continue
            arr = d[f"data.{k}"].numpy()
            if arr.shape[0] != size:
                raise ValueError(f"field {k} has {arr.shape[0]} rows, meta says {size}")
            self.data[k][:size] = arr
        self.size, self.ptr = size, ptr
        self._grids, self._grid_index, self._table = [], {}, None
        for g in d["grids"].numpy():
            self.add_grid(g)
