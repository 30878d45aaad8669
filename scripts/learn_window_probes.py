"""The window learns the controller's reach from fixed-duration probes (issue #19, the window target).

A planner's window Σ should describe where *this* controller gets in H steps from here. Trained by the Bellman
term it sits at its cap; fitted to the displacements the controller achieves toward the subgoals it was given
(``window_loss=likelihood``) it shrinks without end, because those displacements stop at subgoals chosen inside
the window itself (research/learning.md § 4). Here Σ is fitted instead to displacements that do not depend
on the window: **probes**, the controller driven for exactly H primitive steps toward a far target (``--distance``
m away, further than it gets in H steps) in a random direction, from random free cells of random training
layouts (the ``maze=random`` training distribution of ``planner/ball@6``, from a seed stream no validation or
test set uses). The window network then maximises the likelihood of each probe's displacement under N(0, Σ(here)),
the second moment about the start: Σ is the controller's H-step reach covariance, read from the map around the
position (the window's own input: value map and occupancy).

Only the window's network learns; the value map, the passability and every other weight stay those of
``--planner``. ``--sigma-max`` lifts the window's σ bound above the measured reach (the published 6 px is
below the ball's 7 px along a free direction), so that no cap shapes the fit. Probes are split by layout into a
fitting and a held-out part; the held-out negative log-likelihood is reported for the starting window, the
fitted one and a constant Σ (the pooled second moment), together with how many positions sit at the cap.
Writes the planner artifact (``OUT/planner``, for ``hide import``), the probes (``OUT/probes.npz``) and
``OUT/fit.json``.

    python scripts/learn_window_probes.py --out results/learn/window-probes/ball
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def collect(args: argparse.Namespace, controller: Any, layouts: list[Any], cfg: Any) -> dict[str, np.ndarray]:
    """Probes: for each layout, ``--starts`` random free cells × ``--directions`` random angles."""
    from learn_reach_probe import probe, start_at

    from hide.agents.grid import GridFrame
    from hide.hierarchy import make_env

    rng = np.random.default_rng(args.seed)
    env = make_env(args.body, layouts, args.horizon + 1)
    out: dict[str, list[Any]] = {"layout": [], "pos_rc": [], "disp_rc": []}
    t0 = time.perf_counter()
    for li, layout in enumerate(layouts):
        frame = GridFrame.for_layout(layout, cfg.cell_size, cfg.pixels_per_cell)
        free = [(r, c) for r in range(layout.n_rows) for c in range(layout.n_cols) if layout.rows[r][c] != "#"
                and (r, c) != tuple(layout.goal)]
        for k in rng.permutation(len(free))[: args.starts]:
            probe_layout = start_at(layout, *free[int(k)])
            if probe_layout is None:
                continue
            for theta in rng.uniform(0.0, 2.0 * math.pi, args.directions):
                start, end = probe(env, controller, probe_layout, int(rng.integers(2**31)), float(theta),
                                   args.distance, args.horizon, args.reach)
                p0, p1 = frame.world_to_pixel(start), frame.world_to_pixel(end)
                out["layout"].append(li)
                out["pos_rc"].append(p0)
                out["disp_rc"].append(p1 - p0)
        if (li + 1) % 10 == 0 or li + 1 == len(layouts):
            rate = len(out["layout"]) / (time.perf_counter() - t0)
            print(f"probes: layout {li + 1}/{len(layouts)}, {len(out['layout'])} probes ({rate:.1f}/s)",
                  file=sys.stderr, flush=True)
    return {"layout": np.asarray(out["layout"], dtype=np.int64),
            "pos_rc": np.asarray(out["pos_rc"], dtype=np.float32),
            "disp_rc": np.asarray(out["disp_rc"], dtype=np.float32)}


def gaussian_nll(params: Any, d: Any) -> Any:
    """Per-probe negative log-likelihood of displacements ``d`` (B, 2) px under N(0, Σ(params)), without the
    constant log 2π: :meth:`hide.planners.window.WindowParams.nll` written with log(1 − ρ²) for its log1p
    (tested equal). Kept as the fit of ``planner/ball@7`` ran it, so that the published weights reproduce
    bit for bit."""
    import torch

    sr, sc, rho = params.sigma_row, params.sigma_col, params.rho
    a, b = d[:, 0] / sr, d[:, 1] / sc
    one_m = 1.0 - rho * rho
    q = (a * a - 2.0 * rho * a * b + b * b) / one_m
    return 0.5 * q + torch.log(sr) + torch.log(sc) + 0.5 * torch.log(one_m)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--planner", default="planner/ball@6", help="the planner whose window is refitted")
    ap.add_argument("--controller", default="controller/ball@2", help="the controller the probes drive")
    ap.add_argument("--body", default="ball")
    ap.add_argument("--layouts", type=int, default=100, help="random training layouts (8 × 8, p_free 0.75)")
    ap.add_argument("--starts", type=int, default=8, help="random free start cells per layout")
    ap.add_argument("--directions", type=int, default=8, help="random probe directions per start")
    ap.add_argument("--distance", type=float, default=12.0, help="probe target distance (m)")
    ap.add_argument("--horizon", type=int, default=40, help="H, primitive steps per probe")
    ap.add_argument("--reach", type=float, default=None,
                    help="hand the controller the target at most this far (m), as the composed agent's adapter "
                         "does (default: the reach its interface declares, if any)")
    ap.add_argument("--sigma-max", type=float, default=12.0, help="the fitted window's σ bound (px)")
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--held-out", type=float, default=0.2, help="fraction of layouts held out of the fit")
    ap.add_argument("--seed", type=int, default=100, help="layouts, starts, directions and the fit")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    import torch

    from hide.agents.grid import GridFrame, occupancy
    from hide.artifact import save_artifact, write_text_atomic
    from hide.layers import export_layer
    from hide.planners.planner import HiDePlanner
    from hide.registry import Registry
    from hide.training.hac import TrainConfig, random_training_layout

    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    registry = Registry()
    start_planner = registry.load_layer(args.planner, kind="planner")
    controller = registry.load_layer(args.controller, kind="controller")
    cfg = start_planner.config
    if args.reach is None:
        args.reach = float(controller.interface().extra.get("reach", 0.0) or 0.0)
    layout_config = TrainConfig(body="ball", maze="random", seed=args.seed, random_size=8, random_p_free=0.75)
    layouts = [random_training_layout(layout_config, i) for i in range(args.layouts)]
    args.out.mkdir(parents=True, exist_ok=True)
    probes_path = args.out / "probes.npz"
    if probes_path.is_file():  # a rerun (another fit) reuses the probes it collected
        with np.load(probes_path, allow_pickle=False) as z:
            probes = {k: z[k] for k in ("layout", "pos_rc", "disp_rc")}
            collect_s = float(z["collect_s"]) if "collect_s" in z else float("nan")
        if probes["layout"].size and int(probes["layout"].max()) >= args.layouts:
            raise SystemExit(f"{probes_path} holds probes of {int(probes['layout'].max()) + 1} layouts, more than "
                             f"--layouts {args.layouts}: give the --layouts (and --seed) they were collected with")
    else:
        t0 = time.perf_counter()
        probes = collect(args, controller, layouts, cfg)
        collect_s = time.perf_counter() - t0
        tmp = probes_path.with_name(".probes.tmp.npz")
        np.savez(tmp, **probes, collect_s=np.float64(collect_s))
        tmp.replace(probes_path)

    grids = torch.from_numpy(np.stack([occupancy(lay, cfg.pixels_per_cell) for lay in layouts]))
    frames = [GridFrame.for_layout(lay, cfg.cell_size, cfg.pixels_per_cell) for lay in layouts]
    goals = torch.tensor(np.stack([np.floor(f.world_to_pixel(np.asarray(lay.cell_center(*lay.goal, cfg.cell_size))))
                                   for f, lay in zip(frames, layouts, strict=True)]), dtype=torch.long)
    with torch.no_grad():
        values = start_planner.value_map(grids, goals)
    li = torch.from_numpy(probes["layout"])
    pos = torch.from_numpy(probes["pos_rc"])
    disp = torch.from_numpy(probes["disp_rc"])
    rng = np.random.default_rng(args.seed)
    n_held = max(1, int(round(args.held_out * args.layouts)))
    if n_held >= args.layouts or not 0 < args.held_out < 1:
        raise SystemExit(f"--held-out {args.held_out} of {args.layouts} layouts leaves no layout to fit or to hold out")
    held = set(rng.permutation(args.layouts)[:n_held].tolist())
    is_held = torch.tensor([int(i) in held for i in probes["layout"]])

    fitted = HiDePlanner(dataclasses.replace(cfg, sigma_max=args.sigma_max))
    fitted.load_state_dict(start_planner.state_dict())
    window = fitted.attention
    for p in fitted.parameters():
        p.requires_grad_(False)
    trainable = [p for name, p in window.named_parameters() if name.startswith(("net.", "head."))]
    for p in trainable:
        p.requires_grad_(True)
    opt = torch.optim.Adam(trainable, lr=args.lr)

    def nll_of(attention: Any, mask: torch.Tensor) -> tuple[float, np.ndarray]:
        with torch.no_grad():
            idx = li[mask]
            params = attention.params(values[idx], grids[idx].float(), pos[mask])
            nll = gaussian_nll(params, disp[mask])
            sig = torch.stack([params.sigma_row, params.sigma_col], 1).numpy()
        return float(nll.mean()), sig

    fit_idx = torch.nonzero(~is_held).squeeze(1)
    history = []
    for epoch in range(args.epochs):
        perm = fit_idx[torch.randperm(len(fit_idx))]
        total = 0.0
        for chunk in perm.split(256):
            params = window.params(values[li[chunk]], grids[li[chunk]].float(), pos[chunk])
            loss = gaussian_nll(params, disp[chunk]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(chunk)
        if epoch % 10 == 9 or epoch + 1 == args.epochs:
            held_nll, _ = nll_of(window, is_held)
            history.append({"epoch": epoch + 1, "fit_nll": total / len(fit_idx), "held_out_nll": held_nll})
            print(f"epoch {epoch + 1}: fit NLL {total / len(fit_idx):.3f}, held-out {held_nll:.3f}",
                  file=sys.stderr, flush=True)

    d_fit = disp[~is_held].double()
    pooled = (d_fit.T @ d_fit / len(d_fit)).numpy()
    d_held = disp[is_held].double().numpy()
    inv = np.linalg.inv(pooled)
    const_nll = float(np.mean(0.5 * np.einsum("bi,ij,bj->b", d_held, inv, d_held))
                      + 0.5 * np.log(np.linalg.det(pooled)))  # as gaussian_nll: without log 2π
    start_nll, start_sig = nll_of(start_planner.attention, is_held)
    fit_nll, fit_sig = nll_of(window, is_held)

    def at_cap(sig: np.ndarray, cap: float) -> float:
        return float(np.mean(np.max(sig, 1) >= 0.98 * cap))

    record = {
        "method": "the window fitted by maximum likelihood to fixed-duration probes of the controller "
                  "(scripts/learn_window_probes.py)",
        "command": "python " + " ".join(sys.argv), "start": args.planner, "controller": args.controller,
        "seed": args.seed, "layouts": args.layouts, "probes": int(len(li)), "horizon": args.horizon,
        "distance_m": args.distance, "reach_m": args.reach, "sigma_max_px": args.sigma_max, "epochs": args.epochs,
        "lr": args.lr,
        "collect_s": round(collect_s, 1),
    }
    fit = {
        **record,
        "held_out_layouts": len(held), "held_out_probes": int(is_held.sum()),
        "held_out_nll": {"start_window": start_nll, "fitted_window": fit_nll, "constant_sigma": const_nll},
        "pooled_second_moment_px2": pooled.tolist(),
        "held_out_median_sigma_px": {"start_window": np.median(start_sig, 0).tolist(),
                                     "fitted_window": np.median(fit_sig, 0).tolist()},
        "held_out_at_cap": {"start_window": at_cap(start_sig, cfg.sigma_max),
                            "fitted_window": at_cap(fit_sig, args.sigma_max)},
        "history": history,
    }
    tensors, manifest = export_layer(fitted, training=record, results={})
    import shutil

    shutil.rmtree(args.out / "planner", ignore_errors=True)  # a rerun's fit replaces the last one's
    save_artifact(args.out / "planner", tensors, manifest)
    write_text_atomic(args.out / "fit.json", json.dumps(fit, indent=2) + "\n")
    print(json.dumps({k: fit[k] for k in ("probes", "held_out_nll", "held_out_median_sigma_px",
                                          "held_out_at_cap")}, indent=2))


if __name__ == "__main__":
    main()
