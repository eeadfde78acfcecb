"""The ``manipret`` command line.

Commands: ``demo``, ``retarget``, ``synth``, ``dataset``, ``train``. ``manipret CMD --help``
tells each one's options. Exit codes: 0 success, 1 the work failed (bad file, failed
computation), 2 bad usage (checked before any work starts: option values, output folders,
scene names). Errors are one line that says what to fix. A command's outputs are written as a
set (:class:`manipret.io.atomic.OutputSet`): temporaries beside the targets, all renamed at the
end, removed on any failure; a rerun removes what a killed run left.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from manipret.cli_args import (
    Outputs,
    Progress,
    UsageError,
    bundled_names,
    check_out_folder,
    check_outputs,
    check_scene_arg,
    kinds,
    number,
    version,
)
from manipret.errors import ManipretError

__all__ = ["main"]

Command = Callable[[argparse.Namespace], int]


def _load_scene(value: str, what: str, mesh_root: str | None = None):
    """The scene of option ``what``: a scene JSON file, or the name of a bundled scene."""
    from manipret.scene.scene import Scene, bundled_scene

    check_scene_arg(value, what)
    try:
        if Path(value).is_file():
            return Scene.from_file(value, mesh_root=mesh_root)
        return bundled_scene(value)
    except ManipretError as e:
        raise type(e)(f"{what}: {e}") from None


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


def _write_outputs(result, source, target, outs: Outputs, staged) -> list[str]:
    """BVH, report, GLB and pictures of a retargeting result, each written to
    ``staged.stage(path)`` (an :class:`~manipret.io.atomic.OutputSet`); returns the targets."""
    from manipret.io.bvh import save_bvh

    written = []
    if outs.bvh is not None:
        save_bvh(result.motion, staged.stage(outs.bvh), scale=outs.bvh_scale)
        written.append(str(outs.bvh))
    if outs.report is not None:
        _save_report(result, staged.stage(outs.report))
        written.append(str(outs.report))
    if outs.glb is not None:
        from manipret.io.gltf import save_glb

        save_glb(staged.stage(outs.glb), result.motion, target)
        written.append(str(outs.glb))
    if outs.render is not None:
        written += _render(result, source, target, outs.render, staged.stage)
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


def _render(result, source, target, path: Path, stage: Callable[[Path], Path]) -> list[str]:
    """Figure-1-style PNGs: one manipulating and one non-manipulating frame (when present),
    and the timeline plot. ``path`` names the first; the others get suffixes. Each is written
    to ``stage(its path)``."""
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
            stage(p), source, result.source_positions[f], target, out_pos[f], sk, contacts,
            title=f"frame {f} of {len(lab)}", manipulating=bool(lab[f]),
        )  # fmt: skip
        written.append(str(p))
    err = result.report.per_frame.get("contact_error")
    if err is not None:
        tl = path.with_name(f"{path.stem}_timeline{path.suffix}")
        render.plot_timeline(
            stage(tl),
            {"largest kept contact error": np.asarray(err, dtype=float)},
            lab,
            result.motion.fps,
        )
        written.append(str(tl))
    return written


# ------------------------------------------------------------------------------ commands


def _cmd_retarget(args: argparse.Namespace) -> int:
    from manipret.io.atomic import OutputSet
    from manipret.io.bvh import load_bvh
    from manipret.retargeting.pipeline import retarget

    check_outputs(output=args.output, report=args.report, glb=args.glb, render=args.render)
    check_scene_arg(args.source, "--source")
    check_scene_arg(args.target, "--target")
    outs = Outputs.of(args.output, args.report, args.glb, args.render, args.bvh_scale)
    motion = load_bvh(args.input, scale=args.bvh_scale)
    source = _load_scene(args.source, "--source", args.mesh_root)
    target = _load_scene(args.target, "--target", args.mesh_root)
    clf, gen = _models(args)
    bar = Progress("retarget", len(motion), not args.quiet)
    result = retarget(motion, source, target, classifier=clf, generator=gen, progress=bar)
    with OutputSet() as staged:
        written = _write_outputs(result, source, target, outs, staged)
        staged.commit()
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
    from manipret.io.atomic import OutputSet
    from manipret.io.bvh import save_bvh
    from manipret.retargeting.pipeline import retarget
    from manipret.scene.scene import bundled_scene
    from manipret.synth.poses import synthesize_clip, workplace_of

    t0 = time.perf_counter()
    out = Path(args.out)
    check_out_folder(out)
    check_scene_arg(args.target, "--target")
    source = bundled_scene("office")
    target = _load_scene(args.target, "--target", args.mesh_root)
    print(f"source scene: {source.name} ({', '.join(p.name for p in source.parts)})")
    print(f"target scene: {target.name} ({', '.join(p.name for p in target.parts)})")
    kinds = ["leaning_back", "typing", "writing", "phone_call"]
    print(
        f"synthesising a {args.frames}-frame clip in the source scene: {' → '.join(kinds)} (synthetic data)"
    )
    motion, frame_kind = synthesize_clip(
        kinds, workplace_of(source), frames=args.frames, fps=30.0, seed=args.seed
    )
    clf, gen = _models(args)
    bar = Progress("retarget", len(motion), not args.quiet)
    result = retarget(motion, source, target, classifier=clf, generator=gen, progress=bar)
    outs = Outputs(
        out / "retargeted.bvh", out / "report.json", out / "retargeted.glb", out / "comparison.png"
    )
    with OutputSet(create=out) as staged:
        save_bvh(motion, staged.stage(out / "source.bvh"))
        written = _write_outputs(result, source, target, outs, staged)
        staged.commit()
    truth = np.array([k in ("typing", "writing") for k in frame_kind])
    agree = float(np.mean(truth == result.labels))
    _print_summary(result)
    print(f"labels agree with the synthesised interaction types on {100 * agree:.1f}% of frames")
    print("goals: " + ("all met" if result.report.passed else "NOT all met (see report.json)"))
    print("wrote source.bvh, " + ", ".join(Path(w).name for w in written) + f" in {out}/")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from manipret.io.atomic import OutputSet
    from manipret.io.bvh import load_bvh, save_bvh
    from manipret.synth.poses import INTERACTION_TYPES, Participant, synthesize_clip, workplace_of

    check_outputs(output=args.output)
    check_scene_arg(args.scene, "--scene")
    kinds = args.kind
    bad = [k for k in kinds if k not in INTERACTION_TYPES]
    if bad:
        raise UsageError(
            f"--kind: unknown interaction type(s) {', '.join(bad)}; known: {', '.join(INTERACTION_TYPES)}"
        )
    scene = _load_scene(args.scene, "--scene", args.mesh_root)
    person = None
    scale = 1.0
    if args.skeleton:
        person = Participant("user", load_bvh(args.skeleton, scale=args.bvh_scale).skeleton)
        scale = args.bvh_scale if args.bvh_scale is not None else 1.0
    motion, frame_kind = synthesize_clip(
        kinds, workplace_of(scene), person, frames=args.frames, fps=args.fps, seed=args.seed
    )
    labels = Path(args.output).with_suffix(".labels.csv")
    with OutputSet() as staged:
        save_bvh(motion, staged.stage(args.output), scale=scale)  # in --skeleton's units
        with open(staged.stage(labels), "w", encoding="utf-8", newline="") as fh:
            fh.write("frame,manipulating,kind\n")
            for i, k in enumerate(frame_kind):
                fh.write(f"{i},{int(INTERACTION_TYPES[k])},{k}\n")
        staged.commit()
    print(f"wrote {args.output} ({len(motion)} frames at {motion.fps:g} fps) and {labels}")
    return 0


def _cmd_dataset(args: argparse.Namespace) -> int:
    from manipret.io.atomic import atomic_write
    from manipret.synth.poses import INTERACTION_TYPES, participants, synthesize_poses
    from manipret.training import classifier_workplaces, pose_dataset_features

    out = Path(args.out)
    check_out_folder(out)
    poses = synthesize_poses(
        list(INTERACTION_TYPES),
        classifier_workplaces(),
        participants(10, args.seed),
        args.per_combination,
        args.seed,
    )
    x = pose_dataset_features(poses)
    out.mkdir(parents=True, exist_ok=True)  # only now: a failure above leaves no empty folder
    with atomic_write(out / "poses.npz", "wb") as fh:
        np.savez_compressed(
            fh, rotations=poses.rotations, root_positions=poses.root_positions, positions=poses.positions,
            features=x, label=poses.label, kind=poses.kind.astype("U16"), participant=poses.participant,
            workplace=poses.workplace,
        )  # fmt: skip
    with atomic_write(out / "features.csv", "w") as fh:
        fh.write(
            "visual_field_ratio,head_distance,projected_area,manipulating,kind,participant,workplace\n"
        )
        for row, lab, k, p, w in zip(
            x, poses.label, poses.kind, poses.participant, poses.workplace, strict=True
        ):
            fh.write(f"{row[0]:.6f},{row[1]:.6f},{row[2]:.6f},{int(lab)},{k},{p},{w}\n")
    print(f"wrote {len(poses)} labelled synthetic poses to {out}/poses.npz and {out}/features.csv")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from manipret.training import (
        TrainingReport,
        train_classifier,
        train_generator,
        train_on_captures,
    )

    out = Path(args.out)
    check_out_folder(out)
    t0 = time.perf_counter()
    report = TrainingReport()
    if args.data:
        clf, report = train_on_captures(args.data, seed=args.seed, report=report)
    else:
        clf, report = train_classifier(seed=args.seed, report=report)
    print(
        f"poses: {report.n_train} training, {report.n_validation} validation, {report.n_test} test"
    )
    print(
        f"chosen C: {report.C:g}, gamma: {report.gamma:g} (10-fold stratified CV error {report.cv_error:.4f})"
    )
    print(f"validation error: {report.validation_error:.4f}")
    print(f"test error: {report.test_error:.4f}")
    if report.n_held_out:
        print(
            f"held-out participants and furniture error: {report.held_out_error:.4f} ({report.n_held_out} poses)"
        )
    if report.single_feature_test_error:
        s = ", ".join(f"{k} {v:.4f}" for k, v in report.single_feature_test_error.items())
        print(f"best single-feature test error (separability): {s}")
    out.mkdir(parents=True, exist_ok=True)  # only now: a failure above leaves no empty folder
    clf.save(out / "classifier.json")
    if not args.data:
        gen, report = train_generator(seed=args.seed, report=report)
        print(
            f"generator held-out R2: {report.generator_r2:.4f} (mean over outputs), "
            f"{report.generator_r2_variance_weighted:.4f} (variance-weighted)"
        )
        print(
            f"generated poses on unseen heights/tilts: hand contact error {report.generator_hand_error_mm:.2f} mm, "
            f"penetration {report.generator_penetration_cm:.2f} cm"
        )
        gen.save(out / "regressor.json")
    from manipret.io.atomic import atomic_write

    with atomic_write(out / "training_report.json", "w") as fh:
        json.dump(report.to_dict(), fh, indent=1)
    print(f"wrote models to {out}/ in {time.perf_counter() - t0:.0f} s")
    return 0


# ------------------------------------------------------------------------------ parser


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="manipret",
        description="Manipulation-aware retargeting of human–furniture interaction motion.",
    )
    p.add_argument("--version", action="version", version=version())
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bundled = ", ".join(bundled_names())
    scene_help = f"scene JSON file or bundled scene name ({bundled})"
    positive_int, positive = number(int, 0), number(float, 0.0)
    seed = number(int, 0, strict=False)

    def models(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--classifier", help="classifier model JSON (default: the shipped one)")
        sp.add_argument("--generator", help="generator model JSON (default: the shipped one)")
        sp.add_argument("--quiet", action="store_true", help="no progress bar")

    def mesh_root(sp: argparse.ArgumentParser) -> None:
        sp.add_argument(
            "--mesh-root",
            metavar="DIR",
            help="let scene files load meshes from anywhere under DIR (default: only from "
            "the scene file's own folder)",
        )

    d = sub.add_parser(
        "demo", help="retarget a synthetic clip from the bundled office to a very different scene"
    )
    d.add_argument("--out", default="manipret-demo", help="output folder (default: %(default)s)")
    d.add_argument("--target", default="drafting", help=scene_help + " (default: %(default)s)")
    d.add_argument(
        "--frames",
        type=positive_int,
        default=240,
        help="clip length in frames at 30 fps (default: %(default)s)",
    )
    d.add_argument("--seed", type=seed, default=0)
    models(d)
    mesh_root(d)
    d.set_defaults(run=_cmd_demo)

    r = sub.add_parser(
        "retarget", help="retarget a BVH motion from a source scene to a target scene"
    )
    r.add_argument("input", help="input BVH file")
    r.add_argument("--source", required=True, help="source " + scene_help)
    r.add_argument("--target", required=True, help="target " + scene_help)
    r.add_argument("-o", "--output", required=True, help="output BVH file (in the input's units)")
    r.add_argument("--report", help="write the quality report (JSON) here")
    r.add_argument("--glb", help="write a GLB with the target furniture and the animated skeleton")
    r.add_argument("--render", help="write Figure-1-style PNGs (this name and suffixed siblings)")
    r.add_argument(
        "--bvh-scale",
        type=positive,
        default=None,
        help="metres per BVH unit of the input and the output (CMU: 0.056444; default 1)",
    )
    models(r)
    mesh_root(r)
    r.set_defaults(run=_cmd_retarget)

    s = sub.add_parser(
        "synth", help="write a synthetic interaction clip (BVH + per-frame labels CSV)"
    )
    s.add_argument(
        "--scene", required=True, help=scene_help + " with a desk (and a seat, or none to stand)"
    )
    s.add_argument(
        "--kind",
        required=True,
        type=kinds,
        help="interaction type(s), comma-separated, e.g. typing or leaning_back,typing",
    )
    s.add_argument("--frames", type=positive_int, default=120)
    s.add_argument("--fps", type=positive, default=30.0)
    s.add_argument("--seed", type=seed, default=0)
    s.add_argument("--skeleton", help="BVH whose skeleton to use (default: the default humanoid)")
    s.add_argument(
        "--bvh-scale",
        type=positive,
        default=None,
        help="metres per unit of --skeleton; the output BVH is written in these units too",
    )
    s.add_argument("-o", "--output", required=True, help="output BVH (metres unless --bvh-scale)")
    mesh_root(s)
    s.set_defaults(run=_cmd_synth)

    ds = sub.add_parser(
        "dataset", help="write the whole labelled synthetic pose set (NPZ + CSV of features)"
    )
    ds.add_argument("--out", required=True)
    ds.add_argument("--seed", type=seed, default=0)
    ds.add_argument(
        "--per-combination",
        type=positive_int,
        default=3,
        help="poses per type × participant × workplace",
    )
    ds.set_defaults(run=_cmd_dataset)

    t = sub.add_parser(
        "train",
        help="train the classifier and the generator (paper protocol) and print the figures",
    )
    t.add_argument(
        "--out", default="models", help="folder for the model files (default: %(default)s)"
    )
    t.add_argument("--seed", type=seed, default=0)
    t.add_argument(
        "--data", help="train the classifier on your captures: a manifest JSON (see README)"
    )
    t.set_defaults(run=_cmd_train)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    parser = _parser()
    args = parser.parse_args(argv)
    run: Command = args.run
    try:
        return run(args)
    except UsageError as e:
        print(f"manipret {args.command}: error: {e}", file=sys.stderr)
        return 2
    except (ManipretError, OSError) as e:
        print(f"manipret {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"manipret {args.command}: interrupted", file=sys.stderr)
        return 1
