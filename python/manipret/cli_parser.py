"""The ``manipret`` command line's argument parser (:func:`build_parser`); the commands
themselves are in :mod:`manipret.cli`."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping

from manipret.cli_args import bundled_names, kinds, number, version

__all__ = ["build_parser", "Command", "Commands"]

#: A subcommand: parsed arguments in, exit status out.
Command = Callable[[argparse.Namespace], int]
Commands = Mapping[str, Command]


def _eval_parser(
    sub, commands: Commands, models: Callable[[argparse.ArgumentParser], None]
) -> None:
    """The ``eval`` subcommand's options."""
    e = sub.add_parser(
        "eval",
        help="run the fixed evaluation set (demo, synthetic clips of all 12 types, CMU "
        "captures) into real furniture and print the goals per case",
    )
    e.add_argument("--quick", action="store_true", help="a small subset (about a minute)")
    e.add_argument(
        "--out", default="manipret-eval.json", help="JSON results (default: %(default)s)"
    )
    e.add_argument(
        "--jobs", type=number(int, 0), default=2, help="worker processes (default: %(default)s)"
    )
    e.add_argument("--mocap", help="folder of the CMU BVH files (default: ../shared/data/mocap)")
    e.add_argument("--scenes", help="folder of the eval/ scenes (default: the package's)")
    e.add_argument("--only", help="comma-separated case names to run")
    e.add_argument("--pictures", help="write every case's pictures into this folder")
    e.add_argument(
        "--solver",
        choices=("space-time", "per-frame"),
        default="space-time",
        help="the motion solver (default: %(default)s; per-frame: the solver before)",
    )
    models(e)
    e.set_defaults(run=commands["eval"])


def _data_parsers(
    sub, commands: Commands, scene_help: str, mesh_root: Callable[[argparse.ArgumentParser], None]
) -> None:
    """The ``synth``, ``dataset`` and ``train`` subcommands' options."""
    positive_int, positive = number(int, 0), number(float, 0.0)
    seed = number(int, 0, strict=False)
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
    s.set_defaults(run=commands["synth"])

    ds = sub.add_parser(
        "dataset", help="write the whole labelled synthetic pose set (NPZ + CSV of features)"
    )
    ds.add_argument("--out", required=True)
    ds.add_argument("--seed", type=seed, default=0)
    ds.add_argument(
        "--per-combination",
        type=positive_int,
        default=None,
        help="poses made per type × participant × workplace before the checks (default: 3 at a procedural workplace, 1 at a real one)",
    )
    ds.add_argument("--quiet", action="store_true", help="no progress bar")
    ds.set_defaults(run=commands["dataset"])

    t = sub.add_parser(
        "train",
        help="train the classifier and the generator, print every evaluation protocol",
    )
    t.add_argument(
        "--out", default="models", help="folder for the model files (default: %(default)s)"
    )
    t.add_argument("--seed", type=seed, default=0)
    t.add_argument(
        "--data", help="train the classifier on your captures: a manifest JSON (see README)"
    )
    t.add_argument(
        "--jobs", type=number(int, 0), default=2,
        help="worker processes for the synthetic poses and clips, same results at any count "
        "(default: %(default)s)",
    )  # fmt: skip
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(run=commands["train"])


def _batch_parsers(
    sub, commands: Commands, models: Callable[[argparse.ArgumentParser], None]
) -> None:
    """The ``batch`` and ``bench`` subcommands' options."""
    from manipret.batch.chunks import DEFAULT_CHUNK_FRAMES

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
        "--workers", type=number(int, 0, strict=False), default=None,
        help="local worker processes (default: CPU count; 0: one after another in this process)",
    )  # fmt: skip
    b.add_argument(
        "--threads-per-worker", type=number(int, 0), default=1, help="(default: %(default)s)"
    )
    b.add_argument(
        "--bvh-scale",
        type=number(float, 0.0),
        default=None,
        help="metres per BVH unit (CMU: 0.056444)",
    )
    b.add_argument(
        "--chunk-frames", type=number(int, 0, strict=False), default=DEFAULT_CHUNK_FRAMES,
        help="clips longer than this go as overlapping chunks, one task each, stitched back "
        "(default: %(default)s; 0: never)",
    )  # fmt: skip
    b.add_argument(
        "--chunk-overlap", type=number(int, 0), default=None,
        help="frames shared by consecutive chunks (default: one second of frames)",
    )  # fmt: skip
    models(b)
    b.set_defaults(run=commands["batch"])

    k = sub.add_parser("bench", help="print the headline performance table (under two minutes)")
    k.add_argument("--quick", action="store_true", help="smaller inputs (a smoke test)")
    k.add_argument(
        "--only",
        choices=("rays", "FK", "IK", "crowd"),
        help="measure this group of rows alone (without the long-clip row)",
    )
    k.set_defaults(run=commands["bench"])


def build_parser(commands: Commands) -> argparse.ArgumentParser:
    """The whole ``manipret`` parser; ``commands`` maps each subcommand name to its function
    (set as the parsed namespace's ``run``)."""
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
    d.set_defaults(run=commands["demo"])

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
    r.add_argument(
        "--stature", type=positive, default=None,
        help="the performer's standing height in metres (default: estimated from the rest "
        "pose); it scales the classifier's features, the body's capsules and contact reach",
    )  # fmt: skip
    r.add_argument(
        "--chunk-frames", type=number(int, 0), default=None,
        help="stream the clip in overlapping chunks of at most this many frames, the output "
        "written as they finish (memory flat in the clip's length; --report then holds one "
        "report per part; no --glb/--render)",
    )  # fmt: skip
    r.add_argument(
        "--chunk-overlap", type=number(int, 0), default=None,
        help="with --chunk-frames: frames shared by consecutive chunks (default: one second)",
    )  # fmt: skip
    models(r)
    mesh_root(r)
    r.set_defaults(run=commands["retarget"])

    _eval_parser(sub, commands, models)

    _data_parsers(sub, commands, scene_help, mesh_root)

    _batch_parsers(sub, commands, models)
    return p
