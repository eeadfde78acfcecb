"""The ``manipret`` command line.

Commands: ``demo``, ``retarget``, ``eval``, ``synth``, ``dataset``, ``train``, ``batch``,
``bench``.
``manipret CMD --help`` tells each one's options. Exit codes: 0 success, 1 the work failed (bad
file, failed computation), 2 bad usage (checked before any work starts: option values, output
folders, scene names), 3 (:data:`EXIT_GOALS_FAILED`) the outputs are written but a quality goal
is not met (``retarget``, ``demo``: the failing goals are printed; ``eval``: some case misses a
goal). Errors are one line that says what to fix. A command's outputs are written as a set
(:class:`manipret.io.atomic.OutputSet`): temporaries beside the targets, all renamed at the end,
removed on any failure; a rerun removes what a killed run left.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from manipret.cli_args import (
    Outputs,
    Progress,
    UsageError,
    check_out_folder,
    check_outputs,
    check_scene_arg,
)
from manipret.cli_parser import Command, build_parser
from manipret.errors import ManipretError

__all__ = ["main", "EXIT_GOALS_FAILED"]

#: Exit status when the outputs are written but a quality goal is not met.
EXIT_GOALS_FAILED = 3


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
    from manipret.report.files import save_pictures, save_report

    written = []
    if outs.bvh is not None:
        save_bvh(result.motion, staged.stage(outs.bvh), scale=outs.bvh_scale)
        written.append(str(outs.bvh))
    if outs.report is not None:
        save_report(result, staged.stage(outs.report))
        written.append(str(outs.report))
    if outs.glb is not None:
        from manipret.io.gltf import save_glb

        save_glb(staged.stage(outs.glb), result.motion, target)
        written.append(str(outs.glb))
    if outs.render is not None:
        written += save_pictures(result, source, target, outs.render, stage=staged.stage)
    return written


def _goal_status(report, command: str) -> int:
    """0 when every measured goal is met; else print the failing goals on stderr and return
    :data:`EXIT_GOALS_FAILED`."""
    failed = report.failed()
    if not failed:
        return 0
    print(
        f"manipret {command}: outputs written, but goals not met: {', '.join(failed)} "
        f"(exit status {EXIT_GOALS_FAILED})",
        file=sys.stderr,
    )
    return EXIT_GOALS_FAILED


# ------------------------------------------------------------------------------ commands


def _cmd_retarget(args: argparse.Namespace) -> int:
    from manipret.io.atomic import OutputSet
    from manipret.io.bvh import load_bvh
    from manipret.retargeting.pipeline import retarget

    check_outputs(output=args.output, report=args.report, glb=args.glb, render=args.render)
    check_scene_arg(args.source, "--source")
    check_scene_arg(args.target, "--target")
    outs = Outputs.of(args.output, args.report, args.glb, args.render, args.bvh_scale)
    if args.chunk_frames is not None:
        return _cmd_retarget_streamed(args)
    motion = load_bvh(args.input, scale=args.bvh_scale, stature=args.stature)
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
    return _goal_status(result.report, "retarget")


def _print_summary(result) -> None:
    lab = result.labels
    print(
        f"frames: {lab.size}, manipulating: {int(lab.sum())}, not manipulating: {int((~lab).sum())}"
    )
    for line in result.report.lines():
        print("  " + line)


def _cmd_retarget_streamed(args: argparse.Namespace) -> int:
    """``retarget --chunk-frames N`` (:func:`manipret.batch.stream.run_command`)."""
    from manipret.batch.stream import run_command

    if args.glb or args.render:
        raise UsageError("--glb and --render need the whole motion: not with --chunk-frames")
    scenes = (_load_scene(args.source, "--source", args.mesh_root),
              _load_scene(args.target, "--target", args.mesh_root))  # fmt: skip
    bar = Progress("retarget", 1, not args.quiet)
    parts, frames = run_command(args, scenes, _models(args), bar)
    failed = sorted({g for p in parts for g in p["failed"]})
    print(f"{frames} frames in {len(parts)} parts; goals missed in some part: "
          f"{', '.join(failed) or 'none'}")  # fmt: skip
    print("wrote " + ", ".join([args.output] + ([args.report] if args.report else [])))
    return EXIT_GOALS_FAILED if failed else 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from manipret.io.atomic import OutputSet
    from manipret.io.bvh import save_bvh
    from manipret.retargeting.pipeline import retarget
    from manipret.scene.scene import bundled_scene
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import synthesize_clip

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
    print(_stature_hint("source.bvh", motion))
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return _goal_status(result.report, "demo")


def _cmd_eval(args: argparse.Namespace) -> int:
    from manipret.report import evaluation as ev

    t0 = time.perf_counter()
    mocap = ev.find_mocap(args.mocap)
    cases = ev.default_cases(quick=args.quick)
    if args.only:
        want = set(args.only.split(","))
        unknown = want - {c.name for c in cases}
        if unknown:
            raise ManipretError(f"--only: unknown case(s) {', '.join(sorted(unknown))}; "
                                f"known: {', '.join(c.name for c in cases)}")  # fmt: skip
        cases = [c for c in cases if c.name in want]
    n_cap = sum(c.capture is not None for c in cases)
    if mocap is None and n_cap:
        print(f"note: the CMU captures are not in ../shared/data/mocap (pass --mocap DIR); "
              f"their {n_cap} cases are skipped")  # fmt: skip
    print(f"{len(cases)} cases{' (quick set)' if args.quick else ''}, {args.jobs} worker(s)")
    results = ev.evaluate(
        cases, mocap=mocap, scenes=Path(args.scenes) if args.scenes else None,
        models=(args.classifier, args.generator), jobs=args.jobs, progress=not args.quiet,
        pictures=Path(args.pictures) if args.pictures else None, solver=args.solver,
    )  # fmt: skip
    print()
    for line in ev.format_summary(results):
        print(line)
    seconds = time.perf_counter() - t0
    ev.save_results(results, args.out, seconds=seconds, quick=args.quick, jobs=args.jobs)
    print(f"wrote {args.out} in {seconds:.0f} s")
    failed = [r.case.name for r in results if r.failed]
    if failed:
        print(f"manipret eval: {len(failed)} case(s) miss a goal (exit status {EXIT_GOALS_FAILED})",
              file=sys.stderr)  # fmt: skip
        return EXIT_GOALS_FAILED
    return 0


def _cmd_synth(args: argparse.Namespace) -> int:
    from manipret.io.atomic import OutputSet
    from manipret.io.bvh import load_bvh, save_bvh
    from manipret.scene.workplace import workplace_of
    from manipret.synth.poses import INTERACTION_TYPES, Participant, synthesize_clip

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
    print(_stature_hint(args.output, motion))
    return 0


def _stature_hint(path: str, motion) -> str:
    """The line that says how tall the person written to ``path`` is: a BVH file cannot say
    it, and read back without it the stature is estimated (about 5 % more here)."""
    return (f"{path} is a {motion.skeleton.stature:.3f} m person: retarget it with --stature "
            f"{motion.skeleton.stature:.3f} (a BVH file cannot hold it; estimated, it differs)")  # fmt: skip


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
    check_out_folder(out)
    bar = Progress("dataset", 1, enabled=not args.quiet)
    poses, x, real = classifier_dataset(
        args.seed, lambda what, d, t: bar(d, t), per_combination=args.per_combination
    )
    out.mkdir(parents=True, exist_ok=True)  # only now: a failure above leaves no empty folder
    with atomic_write(out / "poses.npz", "wb") as fh:
        np.savez_compressed(
            fh, rotations=poses.rotations, root_positions=poses.root_positions, positions=poses.positions,
            features=x, label=poses.label, kind=poses.kind.astype("U16"), participant=poses.participant,
            workplace=poses.workplace, clip=poses.clip, real=real,
        )  # fmt: skip
    with atomic_write(out / "features.csv", "w") as fh:
        from manipret.classify.features import FEATURE_NAMES

        fh.write(",".join(FEATURE_NAMES) + ",manipulating,kind,participant,workplace,clip,real\n")
        for row, lab, k, p, w, c, r in zip(
            x, poses.label, poses.kind, poses.participant, poses.workplace, poses.clip, real,
            strict=True,
        ):  # fmt: skip
            cols = ",".join(f"{v:.6f}" for v in row)
            fh.write(f"{cols},{int(lab)},{k},{p},{w},{c},{int(r)}\n")
    _print_dropped(poses.dropped, len(poses))
    print(f"wrote {len(poses)} labelled synthetic poses to {out}/poses.npz and {out}/features.csv")
    return 0


def _print_protocols(protocols: list[dict]) -> None:
    from manipret.classify.features import SHIPPED_FEATURES

    print(
        "test error by protocol (hyperparameters chosen on the validation rows; features: "
        "extended = the paper's three and the hands', paper = the paper's three alone; "
        f"the shipped model: {SHIPPED_FEATURES}):"
    )
    print(
        f"  {'protocol':22s} {'features':8s} {'train':>6s} {'val':>5s} {'test':>5s}   {'SVM':>6s} "
        f"{'tree':>6s} {'k-NN':>6s}   (SVM validation error)"
    )
    for p in protocols:
        e = p["errors"]
        print(
            f"  {p['name']:22s} {p.get('features', 'paper'):8s} {p['n_train']:6d} {p['n_validation']:5d} {p['n_test']:5d}   "
            f"{e['svm']:6.4f} {e['tree']:6.4f} {e['knn']:6.4f}   "
            f"({p.get('validation_errors', {}).get('svm', float('nan')):.4f}) {p['description']}"
        )


def _print_clip_split(c: dict) -> None:
    """The clip errors of :class:`manipret.classify.clips.ClipErrors` split into steady and
    in-between frames, overall and per type (raw / smoothed)."""
    s, b = c["steady"], c["between"]
    print(
        f"    steady frames ({c['n_steady']}): {s['raw']:.4f} / {s['smoothed']:.4f} smoothed; "
        f"in-between frames ({c['n_between']}, blended from one type's keyframe to the next "
        f"type's): {b['raw']:.4f} / {b['smoothed']:.4f} smoothed"
    )
    for k, v in c["per_type"].items():
        st, bt = v["steady"], v["between"]
        print(
            f"    {k:13s} steady {st['n']:4d} {st['raw']:.3f} / {st['smoothed']:.3f}   "
            f"in-between {bt['n']:4d} {bt['raw']:.3f} / {bt['smoothed']:.3f}"
        )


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
        clf, report = train_classifier(
            seed=args.seed, report=report, progress=progress, jobs=args.jobs
        )
        _print_dropped(report.dropped, report.n_poses)
        print(f"poses at real CC0 furniture: {report.n_real_poses}")
        cones = ", ".join(f"{k}° {v:.4f}" for k, v in report.cone_validation_error.items())
        print(f"view cone half-angle, grouped validation error: {cones}")
        if report.cone_chosen_deg != report.cone_default_deg:
            print(
                f"  note: the validation rows choose {report.cone_chosen_deg:g}°; the features "
                f"(and this model) use the default {report.cone_default_deg:g}° (FeatureParams)"
            )
        _print_protocols(report.protocols)
        c = report.clip_errors
        print(
            f"  clips, grouped test ({c['n_clips']} clips, {c['n_frames']} frames; grouped SVM): "
            f"per frame {c['raw']:.4f}, labels smoothed ({c['min_frames']}-frame segments) "
            f"{c['smoothed']:.4f}; {c['clips_all_right']} clips right on every frame"
        )
        _print_clip_split(c)
        print(
            f"shipped classifier: all {report.n_poses} poses, C {report.C:g}, gamma {report.gamma:g} "
            "(chosen on the grouped validation rows)"
        )
        s = ", ".join(f"{k} {v:.4f}" for k, v in report.single_feature_test_error.items())
        print(f"best single feature alone, grouped split: {s}")
    if report.single_feature_test_error and args.data:
        s = ", ".join(f"{k} {v:.4f}" for k, v in report.single_feature_test_error.items())
        print(f"best single-feature test error (separability): {s}")
    out.mkdir(parents=True, exist_ok=True)  # only now: a failure above leaves no empty folder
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
        chunk_frames=args.chunk_frames or None, chunk_overlap=args.chunk_overlap,
    )  # fmt: skip
    print(table(result.summary))
    rate = len(result.ran) / result.seconds if result.seconds > 0 else 0.0
    print(
        f"{len(result.ran)} clips in {result.seconds:.1f} s ({rate:.2f} clips/s) on {result.workers} worker(s)"
    )
    print(f"wrote {args.out}/summary.json and {args.out}/manifest.json")
    return 1 if result.failed else 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from manipret.report.bench import format_table, run_bench

    t0 = time.perf_counter()
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"manipret bench: {os.cpu_count()} CPUs, load average {load}")
    rows = run_bench(quick=args.quick, progress=lambda m: print(m, file=sys.stderr), only=args.only)
    print(format_table(rows))
    print(f"({time.perf_counter() - t0:.0f} s; how each row is measured: manipret.report.bench)")
    return 0


def _parser() -> argparse.ArgumentParser:
    """The whole parser, each subcommand's ``run`` set to its function here (also what the
    fuzz harness parses with)."""
    return build_parser(
        {
            "demo": _cmd_demo,
            "retarget": _cmd_retarget,
            "eval": _cmd_eval,
            "synth": _cmd_synth,
            "dataset": _cmd_dataset,
            "train": _cmd_train,
            "batch": _cmd_batch,
            "bench": _cmd_bench,
        }
    )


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
