"""Retargeting quality over a set of clips, not one demo: how often every goal is met.

Synthetic two-part clips (:func:`manipret.synth.poses.synthesize_clip`: one interaction, then
another, with a blended change between them) from the bundled office scene to the bundled
drafting table and bar stool, 60 frames each at 30 fps. Each is retargeted with the default
options and the shipped models; the table gives, per clip, the jerk ratio (retargeted over
source), the deepest penetration and the share of frames deeper than 1 mm, and which goals of
its :class:`~manipret.report.metrics.QualityReport` it misses; then the share of clips that meet
every goal and the median jerk ratio. These are measurements, not thresholds: nothing here
fails because a figure is poor, only when an output is invalid (bone lengths, a lost
manipulation contact).

    python -m pytest benches/bench_quality.py -s                      # 8 clips
    python -m pytest benches/bench_quality.py --benchmark-disable     # CI: 2 clips
"""

from __future__ import annotations

import manipret
import numpy as np
import pytest
from manipret.scene.workplace import workplace_of
from manipret.synth.poses import synthesize_clip

#: (interaction types, seed) of the clips.
CLIPS: list[tuple[list[str], int]] = [
    (["leaning_back", "typing"], 1),
    (["leaning_back", "typing"], 2),
    (["leaning_back", "typing"], 3),
    (["typing", "phone_call"], 1),
    (["typing", "phone_call"], 2),
    (["writing", "stretching"], 1),
    (["elbow_rest", "writing"], 1),
    (["reading", "looking_away"], 2),
]


def test_quality_over_clips(request, benchmark):
    quick = request.config.getoption("benchmark_disable", False)
    clips = CLIPS[2:4] if quick else CLIPS
    source, target = manipret.bundled_scene("office"), manipret.bundled_scene("drafting")
    clf, gen = manipret.ManipulationClassifier.default(), manipret.ReferencePoseGenerator.default()
    motions = [
        synthesize_clip(kinds, workplace_of(source), frames=60, fps=30.0, seed=seed)[0]
        for kinds, seed in clips
    ]

    def run_all():
        return [
            manipret.retarget(m, source, target, classifier=clf, generator=gen) for m in motions
        ]

    results = benchmark.pedantic(run_all, rounds=1, iterations=1)
    rows, passed, jerks = [], 0, []
    for (kinds, seed), res in zip(clips, results, strict=True):
        rep = res.report
        assert rep.bone_length_error < 1e-5
        assert not (rep.contact_error_manipulation_max > 0.005)  # NaN: none measured
        missed = rep.failed()  # measured and out of bounds (n/a goals are not misses)
        passed += not missed
        jerks.append(rep.jerk_ratio)
        rows.append(
            f"  {' → '.join(kinds):28s} seed {seed}   jerk ×{rep.jerk_ratio:5.1f}   "
            f"penetration {rep.penetration_max_depth * 1000:4.1f} mm on "
            f"{100 * rep.penetration_frame_ratio:4.1f} % of frames   "
            f"{'all goals met' if not missed else 'misses ' + ', '.join(missed)}"
        )
    print(f"\nretarget office → drafting, {len(clips)} clips of 60 frames (synthetic):")
    print("\n".join(rows))
    print(
        f"  every goal met on {passed} of {len(clips)} clips; "
        f"median jerk ratio ×{float(np.median(jerks)):.1f}"
    )
    assert np.isfinite(jerks).all()


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(pytest.main([__file__, "-s"]))
