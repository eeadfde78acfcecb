"""The ``manipret`` command line.

Commands: ``demo``, ``retarget``, ``synth``, ``dataset``, ``train``, ``batch``. ``manipret CMD
--help`` tells each one's options. Exit codes: 0 success, 1 the work failed (bad file, failed
computation), 2 bad usage. Errors are one line that says what to fix. Every output file is
written atomically (a temporary file, then a rename): a failure never leaves half a file.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from manipret.errors import ManipretError

__all__ = ["main"]

Command = Callable[[argparse.Namespace], int]


class Progress:
    """A one-line progress bar on stderr (silent when stderr is not a terminal and ``quiet``)."""

    def __init__(self, label: str, total: int, enabled: bool = True) -> None:
        self.label, self.total, self.enabled = label, max(1, total), enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self._last = -1

    def __call__(self, done: int, total: int | None = None) -> None:
        if not self.enabled:
            return
        total = total or self.total
        pct = int(100 * done / max(1, total))
        if pct == self._last and done < total:
            return
        self._last = pct
        bar = "#" * (pct // 4) + "-" * (25 - pct // 4)
        el = time.perf_counter() - self.t0
        sys.stderr.write(f"\r{self.label} [{bar}] {done}/{total} {el:5.1f}s")
        if done >= total:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _load_scene(path: str, what: str):
    from manipret.scene.scene import Scene

    return Scene.from_file(path)


def _models(args: argparse.Namespace):
    from manipret.classify.classifier import ManipulationClassifier
    from manipret.refpose.generator import ReferencePoseGenerator

    clf = (
        ManipulationClassifier.load(args.classifier)
        if args.classifier
        else ManipulationClassifier.default()
    )
    gen = (
        ReferencePoseGenerator.load(args.generator)
        if args.generator
        else ReferencePoseGenerator.default()
    )
    return clf, gen


def _write_outputs(
    result, source, target, args: argparse.Namespace, out_bvh: Path | None
) -> list[str]:
    """BVH, report, GLB and pictures of a retargeting result; returns the paths written."""
    from manipret.io.bvh import save_bvh

    written = []
    if out_bvh is not None:
        save_bvh(result.motion, out_bvh, scale=getattr(args, "bvh_scale_out", 1.0) or 1.0)
        written.append(str(out_bvh))
    if getattr(args, "report", None):
        _save_report(result, Path(args.report))
        written.append(args.report)
    if getattr(args, "glb", None):
        from manipret.io.gltf import save_glb

        save_glb(args.glb, result.motion, target)
        written.append(args.glb)
    if getattr(args, "render", None):
        written += _render(result, source, target, Path(args.render))
    return written


def _save_report(result, path: Path) -> None:
    from manipret.io.atomic import atomic_write

    data = result.report.to_dict(per_frame=True)  # summary, goals, passed, per_frame
    data["labels"] = {
        "manipulating_frames": int(result.labels.sum()),
        "frames": int(result.labels.size),
        "per_frame": result.labels.astype(int).tolist(),
        "scores": np.round(result.scores.astype(float), 4).tolist(),
    }
    data["contacts"] = _contact_summary(result)
    with atomic_write(path, "w") as fh:
        json.dump(data, fh, indent=1, allow_nan=False, default=_json_default)


def _json_default(o: object) -> object:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def _contact_summary(result) -> list[dict]:
    """Contacts grouped by (joint, source part, kind, status) with frame counts and errors."""
    groups: dict[tuple, list] = {}
    for c in result.contacts:
        groups.setdefault((c.joint, c.source_part, c.part, c.kind, c.status), []).append(c)
    out = []
    for (joint, sp, tp, kind, status), cs in sorted(
        groups.items(), key=lambda kv: (kv[0][0], kv[0][3], kv[0][4])
    ):
        errs = np.array([c.error for c in cs], dtype=float)
        errs = errs[np.isfinite(errs)]
        out.append(
            {
                "joint": joint,
                "source_part": sp,
                "target_part": tp,
                "kind": kind,
                "status": status,
                "frames": len(cs),
                "error_max_m": round(float(errs.max()), 6) if errs.size else None,
                "error_mean_m": round(float(errs.mean()), 6) if errs.size else None,
            }
        )
    return out


def _render(result, source, target, path: Path) -> list[str]:
    """Figure-1-style PNGs: one manipulating and one non-manipulating frame (when present),
    and the timeline plot. ``path`` names the first; the others get suffixes."""
    from manipret.report import render

    sk = result.motion.skeleton
    out_pos = result.motion.positions()
    written = []
    frames = []
    lab = result.labels
    if lab.any():
        idx = np.flatnonzero(lab)
        frames.append(("manipulating", int(idx[len(idx) // 2])))
    if (~lab).any():
        idx = np.flatnonzero(~lab)
        frames.append(("not_manipulating", int(idx[len(idx) // 2])))
    for k, (name, f) in enumerate(frames):
        p = path if k == 0 else path.with_name(f"{path.stem}_{name}{path.suffix}")
        contacts = [
            {
                "joint": c.joint if c.joint in sk.names else sk.roles[c.joint],
                "status": c.status,
                "kind": c.kind,
            }
            for c in result.contacts_of(f)
        ]
        render.render_comparison(
            p, source, result.source_positions[f], target, out_pos[f], sk, contacts,
            title=f"frame {f} of {len(lab)}", manipulating=bool(lab[f]),
        )  # fmt: skip
        written.append(str(p))
    err = result.report.per_frame.get("contact_error")
    if err is not None:
        tl = path.with_name(f"{path.stem}_timeline{path.suffix}")
        render.plot_timeline(
            tl, {"largest kept contact error": np.asarray(err, dtype=float)}, lab, result.motion.fps
        )
        written.append(str(tl))
    return written


# ------------------------------------------------------------------------------ commands


def _cmd_retarget(args: argparse.Namespace) -> int:
    from manipret.io.bvh import load_bvh
    from manipret.retargeting.pipeline import retarget

    motion = load_bvh(args.input, scale=args.bvh_scale)
    source = _load_scene(args.source, "--source")
    target = _load_scene(args.target, "--target")
    clf, gen = _models(args)
    bar = Progress("retarget", len(motion), not args.quiet)
    result = retarget(motion, source, target, classifier=clf, generator=gen, progress=bar)
    args.bvh_scale_out = 1.0 / args.bvh_scale if args.bvh_scale else 1.0
    written = _write_outputs(result, source, target, args, Path(args.output))
    _print_summary(result)
    print("wrote " + ", ".join(written))
    return 0


def _print_summary(result) -> None:
    lab = result.labels
    print(
        f"frames: {lab.size}, manipulating: {int(lab.sum())}, not manipulating: {int((~lab).sum())}"
    )
    for line in result.report.lines():
        print("  " + line)


def _cmd_demo(args: argparse.Namespace) -> int:
    from manipret.io.bvh import save_bvh
    from manipret.retargeting.pipeline import retarget
    from manipret.scene.scene import bundled_scene
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import synthesize_clip

    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    source = bundled_scene("office")
    target = bundled_scene(args.target)
    print(f"source scene: {source.name} ({', '.join(p.name for p in source.parts)})")
    print(f"target scene: {target.name} ({', '.join(p.name for p in target.parts)})")
    kinds = ["leaning_back", "typing", "writing", "phone_call"]
    print(
        f"synthesising a {args.frames}-frame clip in the source scene: {' → '.join(kinds)} (synthetic data)"
    )
    motion, frame_kind = synthesize_clip(
        kinds, workplace_of(source), frames=args.frames, fps=30.0, seed=args.seed
    )
    save_bvh(motion, out / "source.bvh")
    clf, gen = _models(args)
    bar = Progress("retarget", len(motion), not args.quiet)
    result = retarget(motion, source, target, classifier=clf, generator=gen, progress=bar)
    args.report = str(out / "report.json")
    args.glb = str(out / "retargeted.glb")
    args.render = str(out / "comparison.png")
    written = _write_outputs(result, source, target, args, out / "retargeted.bvh")
    truth = np.array([k in ("typing", "writing") for k in frame_kind])
    agree = float(np.mean(truth == result.labels))
    _print_summary(result)
    print(f"labels agree with the synthesised interaction types on {100 * agree:.1f}% of frames")
    print("goals: " + ("all met" if result.report.passed else "NOT all met (see report.json)"))
    print("wrote source.bvh, " + ", ".join(Path(w).name for w in written) + f" in {out}/")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from manipret.io.atomic import atomic_write
    from manipret.io.bvh import load_bvh, save_bvh
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import INTERACTION_TYPES, Participant, synthesize_clip

    kinds = args.kind.split(",")
    bad = [k for k in kinds if k not in INTERACTION_TYPES]
    if bad:
        raise ManipretError(
            f"--kind: unknown interaction type(s) {', '.join(bad)}; known: {', '.join(INTERACTION_TYPES)}"
        )
    scene = _load_scene(args.scene, "--scene")
    person = None
    if args.skeleton:
        person = Participant("user", load_bvh(args.skeleton, scale=args.bvh_scale).skeleton)
    motion, frame_kind = synthesize_clip(
        kinds, workplace_of(scene), person, frames=args.frames, fps=args.fps, seed=args.seed
    )
    save_bvh(motion, args.output)
    labels = Path(args.output).with_suffix(".labels.csv")
    with atomic_write(labels, "w") as fh:
        fh.write("frame,manipulating,kind\n")
        for i, k in enumerate(frame_kind):
            fh.write(f"{i},{int(INTERACTION_TYPES[k])},{k}\n")
    print(f"wrote {args.output} ({len(motion)} frames at {motion.fps:g} fps) and {labels}")
    return 0


def _print_dropped(dropped: dict[str, dict[str, int]], kept: int) -> None:
    miss = sum(d["targets"] for d in dropped.values())
    pen = sum(d["penetration"] for d in dropped.values())
    print(
        f"poses kept: {kept}; dropped: {miss} missing a hard target by > 1 cm, "
        f"{pen} entering the furniture (capsules > 1 cm or a bone through a surface)"
    )
    print("  dropped by type: " + ", ".join(f"{k} {sum(d.values())}" for k, d in dropped.items()))


def _cmd_dataset(args: argparse.Namespace) -> int:
    from manipret.io.atomic import atomic_write
    from manipret.training import classifier_dataset

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bar = Progress("dataset", 1, enabled=not getattr(args, "quiet", False))
    poses, x, real = classifier_dataset(
        args.seed, lambda what, d, t: bar(d, t), per_combination=args.per_combination
    )
    with atomic_write(out / "poses.npz", "wb") as fh:
        np.savez_compressed(
            fh, rotations=poses.rotations, root_positions=poses.root_positions, positions=poses.positions,
            features=x, label=poses.label, kind=poses.kind.astype("U16"), participant=poses.participant,
            workplace=poses.workplace, clip=poses.clip, real=real,
        )  # fmt: skip
    with atomic_write(out / "features.csv", "w") as fh:
        fh.write(
            "visual_field_ratio,head_distance,projected_area,manipulating,kind,participant,workplace,clip,real\n"
        )
        for row, lab, k, p, w, c, r in zip(
            x, poses.label, poses.kind, poses.participant, poses.workplace, poses.clip, real,
            strict=True,
        ):  # fmt: skip
            fh.write(
                f"{row[0]:.6f},{row[1]:.6f},{row[2]:.6f},{int(lab)},{k},{p},{w},{c},{int(r)}\n"
            )
    _print_dropped(poses.dropped, len(poses))
    print(f"wrote {len(poses)} labelled synthetic poses to {out}/poses.npz and {out}/features.csv")
    return 0


def _print_protocols(protocols: list[dict]) -> None:
    print("test error by protocol (hyperparameters chosen on the validation rows):")
    print(
        f"  {'protocol':22s} {'train':>6s} {'val':>5s} {'test':>5s}   {'SVM':>6s} {'tree':>6s} {'k-NN':>6s}"
    )
    for p in protocols:
        e = p["errors"]
        print(
            f"  {p['name']:22s} {p['n_train']:6d} {p['n_validation']:5d} {p['n_test']:5d}   "
            f"{e['svm']:6.4f} {e['tree']:6.4f} {e['knn']:6.4f}   {p['description']}"
        )


def _cmd_train(args: argparse.Namespace) -> int:
    from manipret.training import (
        TrainingReport,
        train_classifier,
        train_generator,
        train_on_captures,
    )

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    report = TrainingReport()
    bars: dict[str, Progress] = {}

    def progress(what: str, done: int, total: int) -> None:
        if what not in bars:
            bars[what] = Progress(what, total, enabled=not args.quiet)
        bars[what](done, total)

    if args.data:
        clf, report = train_on_captures(args.data, seed=args.seed, report=report)
        print(
            f"frames: {report.n_train} training, {report.n_validation} validation, "
            f"{report.n_test} test (whole clips)"
        )
        print(f"chosen C: {report.C:g}, gamma: {report.gamma:g}")
        print(
            f"validation error: {report.validation_error:.4f}, test error: {report.test_error:.4f}"
        )
    else:
        clf, report = train_classifier(seed=args.seed, report=report, progress=progress)
        _print_dropped(report.dropped, report.n_poses)
        print(f"poses at real CC0 furniture: {report.n_real_poses}")
        _print_protocols(report.protocols)
        print(
            f"shipped classifier: all {report.n_poses} poses, C {report.C:g}, gamma {report.gamma:g} "
            "(chosen on the grouped validation rows)"
        )
        s = ", ".join(f"{k} {v:.4f}" for k, v in report.single_feature_test_error.items())
        print(f"best single feature alone, grouped split: {s}")
    if report.single_feature_test_error and args.data:
        s = ", ".join(f"{k} {v:.4f}" for k, v in report.single_feature_test_error.items())
        print(f"best single-feature test error (separability): {s}")
    clf.save(out / "classifier.json")
    if not args.data:
        gen, report = train_generator(seed=args.seed, report=report)
        print(
            f"generator, grouped split ({report.generator_n_train} train / {report.generator_n_test} "
            f"test poses; {report.generator_dropped} dropped): R2 {report.generator_r2:.4f} "
            f"(mean over outputs), {report.generator_r2_variance_weighted:.4f} (variance-weighted)"
        )
        print(
            "  per output: "
            + ", ".join(f"{k} {v:.3f}" for k, v in report.generator_r2_per_output.items())
        )
        print(
            f"generated poses at unseen workplaces: hand capsule to task surface "
            f"{report.generator_hand_gap_median_mm:.1f} mm median, "
            f"{report.generator_hand_gap_max_mm:.1f} mm worst; capsule penetration "
            f"{report.generator_penetration_cm:.2f} cm"
        )
        gen.save(out / "regressor.json")
    from manipret.io.atomic import atomic_write

    report.seconds = time.perf_counter() - t0
    with atomic_write(out / "training_report.json", "w") as fh:
        json.dump(report.to_dict(), fh, indent=1)
    print(f"wrote models to {out}/ in {report.seconds:.0f} s")
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from manipret.batch import run, table

    result = run(
        args.clips, args.out, source=args.source, target=args.target, bvh_scale=args.bvh_scale,
        classifier=args.classifier, generator=args.generator, scheduler=args.scheduler,
        workers=args.workers, threads_per_worker=args.threads_per_worker, progress=not args.quiet,
    )  # fmt: skip
    print(table(result.summary))
    rate = len(result.ran) / result.seconds if result.seconds > 0 else 0.0
    print(
        f"{len(result.ran)} clips in {result.seconds:.1f} s ({rate:.2f} clips/s) on {result.workers} worker(s)"
    )
    print(f"wrote {args.out}/summary.json and {args.out}/manifest.json")
    return 1 if result.failed else 0


# ------------------------------------------------------------------------------ parser


def _learning_commands(sub: Any) -> None:
    """The ``dataset`` and ``train`` subcommands."""
    ds = sub.add_parser(
        "dataset", help="write the whole labelled synthetic pose set (NPZ + CSV of features)"
    )
    ds.add_argument("--out", required=True)
    ds.add_argument("--seed", type=int, default=0)
    ds.add_argument(
        "--per-combination",
        type=int,
        default=None,
        help="poses made per type × participant × workplace before the checks (default: 4)",
    )
    ds.add_argument("--quiet", action="store_true", help="no progress bar")
    ds.set_defaults(run=_cmd_dataset)

    t = sub.add_parser(
        "train",
        help="train the classifier and the generator, print every evaluation protocol",
    )
    t.add_argument(
        "--out", default="models", help="folder for the model files (default: %(default)s)"
    )
    t.add_argument("--seed", type=int, default=0)
    t.add_argument(
        "--data", help="train the classifier on your captures: a manifest JSON (see README)"
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(run=_cmd_train)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="manipret",
        description="Manipulation-aware retargeting of human–furniture interaction motion.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def models(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--classifier", help="classifier model JSON (default: the shipped one)")
        sp.add_argument("--generator", help="generator model JSON (default: the shipped one)")
        sp.add_argument("--quiet", action="store_true", help="no progress bar")

    d = sub.add_parser(
        "demo", help="retarget a synthetic clip from the bundled office to a very different scene"
    )
    d.add_argument("--out", default="manipret-demo", help="output folder (default: %(default)s)")
    d.add_argument(
        "--target", default="drafting", help="bundled target scene (default: %(default)s)"
    )
    d.add_argument(
        "--frames",
        type=int,
        default=240,
        help="clip length in frames at 30 fps (default: %(default)s)",
    )
    d.add_argument("--seed", type=int, default=0)
    models(d)
    d.set_defaults(run=_cmd_demo)

    r = sub.add_parser(
        "retarget", help="retarget a BVH motion from a source scene to a target scene"
    )
    r.add_argument("input", help="input BVH file")
    r.add_argument("--source", required=True, help="source scene JSON")
    r.add_argument("--target", required=True, help="target scene JSON")
    r.add_argument("-o", "--output", required=True, help="output BVH file")
    r.add_argument("--report", help="write the quality report (JSON) here")
    r.add_argument("--glb", help="write a GLB with the target furniture and the animated skeleton")
    r.add_argument("--render", help="write Figure-1-style PNGs (this name and suffixed siblings)")
    r.add_argument(
        "--bvh-scale",
        type=float,
        default=None,
        help="metres per BVH unit (CMU: 0.056444; default 1)",
    )
    models(r)
    r.set_defaults(run=_cmd_retarget)

    s = sub.add_parser(
        "synth", help="write a synthetic interaction clip (BVH + per-frame labels CSV)"
    )
    s.add_argument(
        "--scene", required=True, help="scene JSON with a desk (and a seat, or none to stand)"
    )
    s.add_argument(
        "--kind",
        required=True,
        help="interaction type(s), comma-separated, e.g. typing or leaning_back,typing",
    )
    s.add_argument("--frames", type=int, default=120)
    s.add_argument("--fps", type=float, default=30.0)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--skeleton", help="BVH whose skeleton to use (default: the default humanoid)")
    s.add_argument("--bvh-scale", type=float, default=None, help="metres per unit of --skeleton")
    s.add_argument("-o", "--output", required=True, help="output BVH")
    s.set_defaults(run=_cmd_synth)

    _learning_commands(sub)

    b = sub.add_parser(
        "batch", help="retarget a folder (or a manifest) of clips on Dask, resumably"
    )
    b.add_argument(
        "clips", help="folder of BVH files, or a manifest JSON pairing clips with scenes"
    )
    b.add_argument("--source", help="source scene JSON (required for a folder)")
    b.add_argument("--target", help="target scene JSON (required for a folder)")
    b.add_argument("--out", required=True, help="output folder (outputs, manifest, summary)")
    b.add_argument("--scheduler", help="join a running Dask scheduler, e.g. tcp://host:8786")
    b.add_argument(
        "--workers", type=int, default=None,
        help="local worker processes (default: CPU count; 0: one after another in this process)",
    )  # fmt: skip
    b.add_argument("--threads-per-worker", type=int, default=1, help="(default: %(default)s)")
    b.add_argument(
        "--bvh-scale", type=float, default=None, help="metres per BVH unit (CMU: 0.056444)"
    )
    models(b)
    b.set_defaults(run=_cmd_batch)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    args = _parser().parse_args(argv)
    run: Command = args.run
    try:
        return run(args)
    except (ManipretError, OSError) as e:
        print(f"manipret {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"manipret {args.command}: interrupted", file=sys.stderr)
        return 1
