"""Distil the ceiling study's open-loop recoveries into a feedback policy (behaviour cloning).

The shipped ``learned`` (64x64 tanh MLP, held every 10 ms) ends upright at 20 s (metric.md §2,
criterion ``upright``) on about 58% of the frozen starts; for about two thirds of its failures
a 2-s open-loop prefix found by CMA-ES (:func:`hopper.analysis.ceiling.search_ceiling`),
followed by ``learned`` itself, ends upright.  This script asks whether those recoveries can be
folded back into one feedback policy of the same architecture:

1. ``starts``: draw training starts from the paper's distribution with ``--seed`` (never the
   frozen set, metric.md §1), screen ``learned`` on them (``upright`` at 20 s, ``--dt-screen``)
   and keep up to ``--n-failures`` failures with ``|phi| >= 1.5 rad``.
2. ``search``: the ceiling search on those failures (the settings of ``hopper ceiling
   --success upright --horizon 20 --evals-per-start N``), saved after every few starts.
3. ``dataset``: for every saved start, its confirmed schedule replayed at 1e-4 s with the
   state recorded every 10 ms (the control instants): the first 2 s paired with the schedule's
   normalised action, the rest with ``learned``'s action; plus ``learned``'s own successful
   runs from the broad sample (all ``|phi|``) paired with its own actions.
4. ``train``: the student (``learned``'s MlpSpec, initialised from its weights), by weighted
   regression in torch (``--recovery-weight``: the recovery pairs' share of the loss).
5. ``evaluate``: the student and ``learned`` on the first ``--n-eval`` frozen starts at
   ``--eval-dt`` (``upright``, ``clear`` and ``com`` at 20 s, Wilson intervals, paired
   McNemar tables), and the student on the training failures.
6. ``fragility``: the saved schedules replayed with Gaussian noise of each ``--noise`` level
   on their normalised actions: how exactly a policy would have to reproduce them.

Every stage writes its outputs into ``--out`` and is skipped when they exist (delete a file to
redo its stage); ``config.json`` records the configuration and seeds.  Progress on stderr.

    PYTHONPATH=src python scripts/distill_recoveries.py --out out/distill --seed 20260 \
        --n-starts 1400 --n-failures 300 --evals-per-start 600 --epochs 40
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from hopper.analysis.ceiling import (
    CeilingSettings,
    StartResult,
    actions_to_controls,
    controls_to_actions,
    rollout,
    search_ceiling,
)
from hopper.analysis.ros import Evaluation, compare_evaluations, evaluate_controller, json_ready
from hopper.analysis.stats import paired_table
from hopper.controllers import MlpController
from hopper.controllers.mlp import mlp_actions_numpy
from hopper.evalset import load_eval_set
from hopper.initial_conditions import sample_starts
from hopper.io import provenance, to_json
from hopper.params import ModelParams
from hopper.reproduce.evaluations import load_evaluation, save_evaluation
from hopper.weights import load_controller, save_controller, shipped_weights_path

HORIZON = 20.0
CRITERIA = ("upright", "clear", "com")
#: Spacing of the recorded states: the student's (and learned's) control period [s].
SAMPLE = 0.01


def log(msg: str) -> None:
    print(f"[distill {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def write_json(path: Path, obj: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(to_json(json_ready(obj)) + "\n")
    tmp.replace(path)


def save_npz(path: Path, **arrays: Any) -> None:
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(path)


def ceiling_settings(args: argparse.Namespace) -> CeilingSettings:
    # As `hopper ceiling --success upright --horizon 20 --evals-per-start N` builds them.
    return CeilingSettings(
        success_criterion="upright", horizon=HORIZON, open_loop=2.0, open_loop_knots=10,
        max_evaluations=args.evals_per_start,
    )  # fmt: skip


# --------------------------------------------------------------------------- 1. starts


def stage_starts(args: argparse.Namespace, out: Path, learned: MlpController) -> dict[str, Any]:
    path = out / "starts.npz"
    if path.exists():
        return dict(np.load(path))
    log(f"starts: drawing {args.n_starts} starts with seed {args.seed}; screening learned")
    rng = np.random.default_rng(args.seed)
    phi, alpha, X = sample_starts(args.n_starts, rng, ModelParams())
    t0 = time.perf_counter()
    ev = evaluate_controller(
        learned, X, horizons=(HORIZON,), criterion="upright", dt=args.dt_screen,
        threads=args.threads,
    )  # fmt: skip
    ok = ev.success_for("upright", HORIZON)
    fail = np.flatnonzero(~ok & (np.abs(phi) >= 1.5))
    log(
        f"starts: learned upright on {ok.sum()}/{len(ok)}; {fail.size} failures with "
        f"|phi| >= 1.5 ({time.perf_counter() - t0:.0f} s)"
    )
    fail = fail[: args.n_failures]
    d = {"phi": phi, "alpha": alpha, "states": X, "learned_upright": ok, "failures": fail}
    save_npz(path, **d)
    return d


# --------------------------------------------------------------------------- 2. search


def stage_search(
    args: argparse.Namespace, out: Path, learned: MlpController, starts: dict[str, Any]
) -> list[StartResult]:
    progress_path = out / "search.progress.json"
    final = out / "search.npz"
    x0 = starts["states"][starts["failures"]]
    settings = ceiling_settings(args)
    done: dict[int, StartResult] = {}
    if progress_path.exists():
        for d in json.loads(progress_path.read_text())["results"]:
            r = StartResult.from_dict(d)
            done[r.position] = r
    if final.exists() and len(done) == x0.shape[0]:
        return [done[i] for i in range(x0.shape[0])]
    log(f"search: {x0.shape[0]} failures, {len(done)} already done")
    results = dict(done)
    t0 = time.perf_counter()

    def record(r: StartResult) -> None:
        results[r.position] = r
        if len(results) % 5 == 0 or len(results) == x0.shape[0]:
            write_json(progress_path, {"results": [results[i].to_dict() for i in sorted(results)]})
            saved = sum(v.saved for v in results.values())
            log(
                f"search: {len(results)}/{x0.shape[0]} done, {saved} saved "
                f"({time.perf_counter() - t0:.0f} s this run)"
            )

    found = search_ceiling(
        x0, rng=np.random.default_rng(args.seed + 1), settings=settings, controller=learned,
        done=done, progress=record, concurrent=8, threads=args.threads,
    )  # fmt: skip
    write_json(progress_path, {"results": [r.to_dict() for r in found]})
    save_npz(
        final,
        saved=np.array([r.saved for r in found]),
        controls=np.stack([r.controls for r in found]),
        seed=np.array([r.seed for r in found], dtype=np.int64),
        t_fall=np.array([r.t_fall for r in found]),
        wall_time=np.array([r.wall_time for r in found]),
    )
    return found


# --------------------------------------------------------------------------- 3. dataset


def record_runs(x0: np.ndarray, schedules: np.ndarray, settings: CeilingSettings, learned: Any):
    """Replay schedules (B, K, 2) at 1e-4 s with the state every 10 ms (upright tail included)."""
    return rollout(
        x0, schedules, settings=settings, dt=1e-4, record_every=round(SAMPLE / 1e-4),
        controller=learned,
    )  # fmt: skip


def stage_dataset(
    args: argparse.Namespace,
    out: Path,
    learned: MlpController,
    starts: dict[str, Any],
    found: list[StartResult],
) -> dict[str, Any]:
    path = out / "dataset.npz"
    if path.exists():
        return dict(np.load(path))
    from hopper.integrate import simulate

    settings = ceiling_settings(args)
    rng = np.random.default_rng(args.seed + 2)
    spec, w = learned.spec, learned.weights[0]
    fail = starts["failures"]
    saved = np.flatnonzero([r.saved for r in found])
    log(f"dataset: replaying {saved.size} saved schedules at 1e-4 s")
    X0 = starts["states"][fail[saved]]
    U = np.stack([found[i].controls for i in saved])
    res = record_runs(X0, U, settings, learned)
    assert res.trajectory is not None and res.times is not None
    ok = res.success
    log(f"dataset: {ok.sum()}/{saved.size} replays end upright")
    n_open = round(settings.open_loop / SAMPLE)  # control instants of the prefix
    A_sched = controls_to_actions(U, settings)  # (B, K, 2)
    knot = (np.arange(n_open) * SAMPLE / settings.segment + 1e-9).astype(int)
    rec_s = res.trajectory[ok, :n_open]  # (b, 200, 12): t = 0, 0.01, ..., 1.99
    rec_a = A_sched[ok][:, knot]  # (b, 200, 2)
    rec_start = np.repeat(saved[ok], n_open)
    rec_s = rec_s.reshape(-1, 12)
    rec_a = rec_a.reshape(-1, 2)
    # After the handover: learned's own actions along the saved runs (subsampled).
    tail = res.trajectory[ok, n_open:-1].reshape(-1, 12)
    tail = tail[np.all(np.isfinite(tail), axis=1)]
    tail = tail[rng.permutation(tail.shape[0])[: args.n_tail_pairs]]
    # Learned's successful runs from the broad sample (all |phi|), at dt_screen.
    good = np.flatnonzero(starts["learned_upright"])[: args.n_broad]
    log(f"dataset: recording learned from {good.size} of its successful training starts")
    every = round(SAMPLE / args.dt_screen)
    sim = simulate(
        starts["states"][good], learned, dt=args.dt_screen, horizon=HORIZON,
        record_every=every, threads=args.threads,
    )  # fmt: skip
    assert sim.trajectory is not None
    broad = sim.trajectory[:, :-1].reshape(-1, 12)
    broad = broad[np.all(np.isfinite(broad), axis=1)]
    broad = broad[rng.permutation(broad.shape[0])[: args.n_broad_pairs]]
    keep_s = np.concatenate([tail, broad])
    keep_a = mlp_actions_numpy(keep_s, w, spec)
    d = {
        "recovery_states": rec_s,
        "recovery_actions": rec_a,
        "recovery_start": rec_start,
        "keep_states": keep_s,
        "keep_actions": keep_a,
        "replay_upright": ok,
        "saved_positions": saved,
    }
    log(f"dataset: {rec_s.shape[0]} recovery pairs, {keep_s.shape[0]} learned pairs")
    save_npz(path, **d)
    return d


# --------------------------------------------------------------------------- 4. train


def _torch_mlp(spec: Any, weights: np.ndarray):
    import torch

    layers = spec.unflatten(np.asarray(weights, dtype=np.float64))
    mods: list[Any] = []
    for i, (W, b) in enumerate(layers):
        lin = torch.nn.Linear(W.shape[1], W.shape[0], dtype=torch.float64)
        with torch.no_grad():
            lin.weight.copy_(torch.from_numpy(W))
            lin.bias.copy_(torch.from_numpy(b))
        mods.append(lin)
        if i < len(layers) - 1:
            mods.append(torch.nn.Tanh())
    return torch.nn.Sequential(*mods)


def _export(net: Any, spec: Any) -> MlpController:
    import torch

    layers = [
        (m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy())
        for m in net
        if isinstance(m, torch.nn.Linear)
    ]
    return MlpController(spec.flatten(layers), spec=spec, name="distill")


def _box_error(out: Any, target: Any) -> Any:
    """out - target, ignoring the excess beyond the box when the target is at its limit."""
    import torch

    err = out - target
    err = torch.where(target >= 0.999, torch.clamp(err, max=0.0), err)
    return torch.where(target <= -0.999, torch.clamp(err, min=0.0), err)


def stage_train(
    args: argparse.Namespace, out: Path, learned: MlpController, data: dict[str, Any]
) -> MlpController:
    path = out / "student.npz"
    if path.exists():
        return load_controller(path)
    import torch

    torch.manual_seed(args.seed + 3)
    torch.set_num_threads(args.threads)
    spec, w0 = learned.spec, learned.weights[0]
    net = _torch_mlp(spec, w0)
    ns = spec.network_spec()
    # Sanity: the torch copy acts as learned.
    probe = data["keep_states"][:256]
    with torch.no_grad():
        a = net(torch.from_numpy(ns.scale_inputs(probe))).clamp(-1, 1).numpy()
    assert np.allclose(a, data["keep_actions"][:256], atol=1e-9), "torch copy differs"
    # Hold out 10% of the saved starts' recovery pairs (by start) to watch generalisation.
    starts = np.unique(data["recovery_start"])
    rng = np.random.default_rng(args.seed + 4)
    held = rng.choice(starts, size=max(1, starts.size // 10), replace=False)
    is_val = np.isin(data["recovery_start"], held)
    rs, ra = data["recovery_states"], data["recovery_actions"]
    Xr = torch.from_numpy(ns.scale_inputs(rs[~is_val]))
    Yr = torch.from_numpy(ra[~is_val])
    Xv = torch.from_numpy(ns.scale_inputs(rs[is_val]))
    Yv = torch.from_numpy(ra[is_val])
    Xk = torch.from_numpy(ns.scale_inputs(data["keep_states"]))
    Yk = torch.from_numpy(data["keep_actions"])
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    n_r, n_k = Xr.shape[0], Xk.shape[0]
    batch_r = max(1, round(args.batch * n_r / (n_r + n_k)))
    batch_k = args.batch - batch_r
    steps = max(1, (n_r + n_k) // args.batch)
    lam = args.recovery_weight
    history = []
    t0 = time.perf_counter()

    def val() -> tuple[float, float]:
        with torch.no_grad():
            ev = float((_box_error(net(Xv).clamp(-1, 1), Yv) ** 2).mean())
            ek = float((net(Xk[:20000]).clamp(-1, 1) - Yk[:20000]).pow(2).mean())
        return ev, ek

    log(f"train: {n_r} recovery pairs (+{int(is_val.sum())} held out), {n_k} learned pairs")
    v0 = val()
    log(f"train: before: held-out recovery mse {v0[0]:.4f}, learned-pairs mse {v0[1]:.5f}")
    for epoch in range(args.epochs):
        pr, pk = torch.randperm(n_r), torch.randperm(n_k)
        tot = 0.0
        for s in range(steps):
            ir = pr[(s * batch_r) % n_r :][:batch_r]
            ik = pk[(s * batch_k) % n_k :][:batch_k]
            lr_ = (_box_error(net(Xr[ir]), Yr[ir]) ** 2).mean()
            lk = (_box_error(net(Xk[ik]), Yk[ik]) ** 2).mean()
            loss = lam * lr_ + (1.0 - lam) * lk
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach())
        v = val()
        history.append({"epoch": epoch, "loss": tot / steps, "val_recovery": v[0], "learned": v[1]})
        log(
            f"train: epoch {epoch + 1}/{args.epochs} loss {tot / steps:.4f} held-out recovery "
            f"{v[0]:.4f} learned-pairs {v[1]:.5f} ({time.perf_counter() - t0:.0f} s)"
        )
    student = _export(net, spec)
    check = mlp_actions_numpy(probe, student.weights[0], spec)
    with torch.no_grad():
        a = net(torch.from_numpy(ns.scale_inputs(probe))).clamp(-1, 1).numpy()
    assert np.allclose(check, a, atol=1e-9)
    save_controller(
        path, student,
        extra={"trained_by": "scripts/distill_recoveries.py", "seed": args.seed,
               "recovery_weight": lam, "epochs": args.epochs, "lr": args.lr},
    )  # fmt: skip
    write_json(
        out / "training.json",
        {"history": history, "before": {"val_recovery": v0[0], "learned": v0[1]},
         "wall_time_s": time.perf_counter() - t0, "n_recovery": n_r,
         "n_recovery_held_out": int(is_val.sum()), "n_learned": n_k},
    )  # fmt: skip
    return load_controller(path)


# --------------------------------------------------------------------------- 5. evaluate


def _eval(controller: Any, X: np.ndarray, dt: float, threads: int) -> Evaluation:
    return evaluate_controller(
        controller, X, horizons=(HORIZON,), criterion="upright", dt=dt, threads=threads
    )


def _save_eval(path: Path, ev: Evaluation) -> None:
    save_npz(path, **{c: ev.success_for(c, HORIZON) for c in CRITERIA}, t_fall=ev.t_fall,
             wall_time=np.array(ev.wall_time))  # fmt: skip


def stage_evaluate(
    args: argparse.Namespace,
    out: Path,
    learned: MlpController,
    student: MlpController,
    starts: dict[str, Any],
) -> dict[str, Any]:
    path = out / f"evaluation_dt{args.eval_dt:g}_n{args.n_eval}.json"
    if path.exists():
        return json.loads(path.read_text())
    # The student on its own training failures (screening step).
    Xf = starts["states"][starts["failures"]]
    t0 = time.perf_counter()
    evf = _eval(student, Xf, args.dt_screen, args.threads)
    train_fail = {c: evf.criterion_summary(c, HORIZON) for c in CRITERIA}
    log(
        f"evaluate: student upright on {train_fail['upright']['successes']}/{Xf.shape[0]} "
        f"training failures of learned (dt {args.dt_screen:g}, {time.perf_counter() - t0:.0f} s)"
    )
    es = load_eval_set()
    X = es.states[: args.n_eval]
    report: dict[str, Any] = {
        "eval_set_sha256": es.sha256, "n": int(X.shape[0]), "dt": args.eval_dt,
        "horizon": HORIZON, "training_failures_dt_screen": train_fail,
    }  # fmt: skip
    evs = {}
    for name, c in (("student", student), ("learned", learned)):
        cache = out / f"eval_{name}_dt{args.eval_dt:g}_n{args.n_eval}.npz"
        t0 = time.perf_counter()
        full = None
        if name == "learned" and args.learned_eval:
            full = Path(args.learned_eval) / f"learned_dt{args.eval_dt:g}_n{args.n_eval}.npz"
        if full is not None and full.exists():
            ev = load_evaluation(full)
            log(f"evaluate: learned from {full}")
        else:
            ev = _eval(c, X, args.eval_dt, args.threads)
            if full is not None:
                full.parent.mkdir(parents=True, exist_ok=True)
                save_evaluation(full, ev)
        _save_eval(cache, ev)
        evs[name] = ev
        report[name] = {cr: ev.criterion_summary(cr, HORIZON) for cr in CRITERIA}
        report[name]["wall_time_s"] = ev.wall_time
        log(
            f"evaluate: {name}: "
            + ", ".join(f"{cr} {report[name][cr]['ros']:.1%}" for cr in CRITERIA)
            + f" ({time.perf_counter() - t0:.0f} s)"
        )
    paired = {}
    for cr in CRITERIA:
        a, b = evs["student"], evs["learned"]
        if cr == "upright":
            paired[cr] = compare_evaluations(a, b, HORIZON).to_dict()
        else:
            sa, sb = a.success_for(cr, HORIZON), b.success_for(cr, HORIZON)
            paired[cr] = paired_table(sa, sb).to_dict()
    report["paired_student_vs_learned"] = paired
    rev = evs["student"].revolutions
    if rev is not None:
        report["student_abs_revolutions_gt_1"] = int(np.count_nonzero(np.abs(rev) > 1.0))
        report["learned_abs_revolutions_gt_1"] = int(
            np.count_nonzero(np.abs(evs["learned"].revolutions) > 1.0)
        )
    write_json(path, report)
    return report


# --------------------------------------------------------------------------- 6. fragility


def stage_fragility(
    args: argparse.Namespace,
    out: Path,
    learned: MlpController,
    starts: dict[str, Any],
    found: list[StartResult],
) -> dict[str, Any]:
    """How many saved schedules still end upright with Gaussian noise on their actions."""
    path = out / "fragility.json"
    if path.exists():
        return json.loads(path.read_text())
    settings = ceiling_settings(args)
    saved = np.flatnonzero([r.saved for r in found])
    X0 = starts["states"][starts["failures"][saved]]
    A = controls_to_actions(np.stack([found[i].controls for i in saved]), settings)
    rng = np.random.default_rng(args.seed + 5)
    rows = []
    for sigma in args.noise:
        noisy = np.clip(A + sigma * rng.standard_normal(A.shape), -1.0, 1.0)
        res = rollout(
            X0, actions_to_controls(noisy, settings), settings=settings, dt=1e-4,
            controller=learned, threads=args.threads,
        )  # fmt: skip
        rows.append({"sigma": sigma, "upright": int(res.success.sum()), "of": int(saved.size)})
        log(
            f"fragility: noise {sigma:g} on the actions: {rows[-1]['upright']}/{saved.size} upright"
        )
    report = {
        "what": "saved schedules replayed at dt 1e-4 s with N(0, sigma^2) added to every "
        "normalised action of every hold (then clipped to [-1, 1]), learned after 2 s; "
        "upright at 20 s",
        "seed": args.seed + 5,
        "rows": rows,
    }
    write_json(path, report)
    return report


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--seed", type=int, default=20260, help="seed of the training starts")
    p.add_argument("--n-starts", type=int, default=1400, help="training starts drawn")
    p.add_argument("--n-failures", type=int, default=300, help="failures searched (at most)")
    p.add_argument("--evals-per-start", type=int, default=600, help="search budget per start")
    p.add_argument("--dt-screen", type=float, default=5e-4, help="RK4 step of the screening")
    p.add_argument("--n-broad", type=int, default=400, help="learned runs kept as data")
    p.add_argument("--n-broad-pairs", type=int, default=100_000)
    p.add_argument("--n-tail-pairs", type=int, default=60_000)
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--batch", type=int, default=2048)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument(
        "--recovery-weight", type=float, default=0.5,
        help="share of the loss on the recovery pairs (the rest on learned's own)",
    )  # fmt: skip
    p.add_argument("--n-eval", type=int, default=2000, help="first frozen starts evaluated")
    p.add_argument("--eval-dt", type=float, default=1e-4, help="RK4 step of the evaluation")
    p.add_argument(
        "--noise", type=float, nargs="*", default=[0.002, 0.005, 0.01, 0.02, 0.1],
        help="noise levels of the fragility check (normalised actions)",
    )  # fmt: skip
    p.add_argument(
        "--learned-eval", default=None, metavar="DIR",
        help="cache of learned's evaluation (shared by runs on the same frozen starts)",
    )  # fmt: skip
    p.add_argument("--threads", type=int, default=1, help="simulator and torch threads (<= 2)")
    p.add_argument("--stop-after", choices=("starts", "search", "dataset", "train"))
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "config.json"
    local = ("stop_after", "n_eval", "eval_dt", "learned_eval", "noise")
    cfg = {k: v for k, v in vars(args).items() if k not in local}
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        diff = {k: (old["args"].get(k), v) for k, v in cfg.items() if old["args"].get(k) != v}
        if diff:
            p.error(f"--out {out} holds a run with other options {diff}")
    else:
        write_json(
            cfg_path,
            {"args": cfg, "ceiling_settings": dataclasses.asdict(ceiling_settings(args)),
             "seeds": {"starts": args.seed, "search": args.seed + 1, "dataset": args.seed + 2,
                       "torch": args.seed + 3, "held_out": args.seed + 4},
             "learned": str(shipped_weights_path("learned").name), "provenance": provenance()},
        )  # fmt: skip
    learned = load_controller(shipped_weights_path("learned"))
    assert isinstance(learned, MlpController)
    starts = stage_starts(args, out, learned)
    if args.stop_after == "starts":
        return 0
    found = stage_search(args, out, learned, starts)
    if args.stop_after == "search":
        return 0
    data = stage_dataset(args, out, learned, starts, found)
    if args.stop_after == "dataset":
        return 0
    student = stage_train(args, out, learned, data)
    if args.stop_after == "train":
        return 0
    report = stage_evaluate(args, out, learned, student, starts)
    report["fragility"] = stage_fragility(args, out, learned, starts, found)
    print(to_json(json_ready(report)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
