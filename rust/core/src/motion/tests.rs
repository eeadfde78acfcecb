//! Tests of the space-time motion solve on hand-built cases whose answer is known.

use super::*;
use crate::scene::test_cube as cube;
use crate::skeleton::JointLimits;

/// A root with an arm: shoulder (free) → elbow (free) → wrist end site, along +x.
fn arm() -> Skeleton {
    let pi = std::f32::consts::PI;
    let parents = vec![-1, 0, 1, 2];
    let offsets = vec![
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.3, 0.0, 0.0),
        Vec3::new(0.3, 0.0, 0.0),
    ];
    let lo = vec![
        Vec3::splat(-pi),
        Vec3::splat(-pi),
        Vec3::splat(-pi),
        Vec3::ZERO,
    ];
    let hi = vec![
        Vec3::splat(pi),
        Vec3::splat(pi),
        Vec3::splat(pi),
        Vec3::ZERO,
    ];
    Skeleton::new(
        parents,
        offsets,
        JointLimits {
            lower: lo,
            upper: hi,
        },
    )
    .unwrap()
}

/// A box `[x0, x1] × [y0, y1] × [z0, z1]` as a closed scene part.
fn boxed(lo: Vec3, hi: Vec3) -> SceneGeometry {
    let (v, f) = cube();
    let v = v.into_iter().map(|p| lo + p * (hi - lo)).collect();
    SceneGeometry::new(vec![("box".into(), v, f)]).unwrap()
}

fn capsules() -> Vec<Capsule> {
    vec![
        Capsule {
            parent: 1,
            child: 2,
            radius: 0.04,
            floor_radius: 0.04,
        },
        Capsule {
            parent: 2,
            child: 3,
            radius: 0.04,
            floor_radius: 0.04,
        },
    ]
}

/// Deepest overlap of the capsules with the box, sampled every 5 mm (not the solver's samples).
fn overlap(sk: &Skeleton, rot: &[Quat], root: Vec3, lo: Vec3, hi: Vec3) -> f32 {
    let (pos, _) = sk.forward(rot, root);
    let mut worst = f32::NEG_INFINITY;
    for c in capsules() {
        for i in 0..=120 {
            let p = pos[c.parent].lerp(pos[c.child], i as f32 / 120.0);
            // Exact signed distance of the box.
            let q = (p - (lo + hi) * 0.5).abs() - (hi - lo) * 0.5;
            let sdf = q.max(Vec3::ZERO).length() + q.max_element().min(0.0);
            worst = worst.max(c.radius - sdf);
        }
    }
    worst
}

struct Case {
    sk: Skeleton,
    spec: MotionSpec,
    targets: Vec<Vec3>,
    weights: Vec<f32>,
    rot: Vec<Quat>,
    root: Vec<Vec3>,
    /// Start rotations (the reference is `rot`).
    init: Vec<Quat>,
}

impl Case {
    /// `frames` frames of the arm at rest, the wrist targeted at `wrist(f)` with weight `w`.
    fn new(frames: usize, w: f32, wrist: impl Fn(usize) -> Vec3) -> Case {
        let sk = arm();
        let spec = MotionSpec {
            target_joints: vec![3],
            fixed: vec![false; 4],
            capsules: capsules(),
        };
        Case {
            sk,
            spec,
            targets: (0..frames).map(wrist).collect(),
            weights: vec![w; frames],
            rot: vec![Quat::IDENTITY; frames * 4],
            root: vec![Vec3::ZERO; frames],
            init: vec![Quat::IDENTITY; frames * 4],
        }
    }

    fn solve(&self, scene: Option<&SceneGeometry>, opts: &MotionOptions) -> MotionSolution {
        let pr = MotionProblem {
            targets: &self.targets,
            target_weights: &self.weights,
            reference_rotations: &self.rot,
            reference_roots: &self.root,
            init_rotations: &self.init,
            init_roots: &self.root,
            dynamics_rotations: &self.rot,
            dynamics_roots: &self.root,
        };
        solve_motion(
            &self.sk,
            &self.spec,
            &pr,
            Obstacles {
                furniture: scene,
                floor: None,
            },
            opts,
        )
        .unwrap()
    }
}

fn wrist_error(c: &Case, s: &MotionSolution, f: usize) -> f32 {
    let (pos, _) = c.sk.forward(&s.rotations[f * 4..(f + 1) * 4], s.roots[f]);
    (pos[3] - c.targets[f]).length()
}

#[test]
fn targets_are_reached_without_obstacles() {
    let c = Case::new(10, 100.0, |f| Vec3::new(0.3, 0.3 + 0.01 * f as f32, 0.1));
    let s = c.solve(
        None,
        &MotionOptions {
            root_weight: 100.0,
            ..Default::default()
        },
    );
    for f in 0..10 {
        assert!(
            wrist_error(&c, &s, f) < 2e-3,
            "frame {f}: {}",
            wrist_error(&c, &s, f)
        );
    }
}

#[test]
fn a_capsule_3_cm_into_a_box_comes_out() {
    // The arm at rest lies along +x at y = 0; the box's top is 3 cm above the forearm axis
    // minus its radius (the capsule is 3 cm deep), nothing else pulls.
    let (lo, hi) = (Vec3::new(0.35, -0.5, -0.5), Vec3::new(1.0, -0.01, 0.5));
    let c = Case {
        weights: vec![0.0; 5],
        ..Case::new(5, 0.0, |_| Vec3::ZERO)
    };
    assert!((overlap(&c.sk, &c.rot[..4], Vec3::ZERO, lo, hi) - 0.03).abs() < 1e-3);
    let scene = boxed(lo, hi);
    let opts = MotionOptions {
        root_weight: 100.0,
        ..Default::default()
    };
    let s = c.solve(Some(&scene), &opts);
    for f in 0..5 {
        let d = overlap(&c.sk, &s.rotations[f * 4..(f + 1) * 4], s.roots[f], lo, hi);
        assert!(d < 1e-3, "frame {f}: still {d} m deep");
    }
}

#[test]
fn a_pop_in_the_init_is_smoothed_and_windows_agree() {
    // The wrist's target is constant; frame 20's start pose is off by a big rotation (a pop,
    // as a per-frame IK can leave): the solve brings it back in line with its neighbours.
    let mut c = Case::new(60, 100.0, |_| Vec3::new(0.4, 0.3, 0.1));
    c.init[20 * 4 + 1] = Quat::from_rotation_z(0.8);
    let whole = c.solve(
        None,
        &MotionOptions {
            window: 60,
            overlap: 0,
            ..Default::default()
        },
    );
    let windows = c.solve(
        None,
        &MotionOptions {
            window: 16,
            overlap: 6,
            ..Default::default()
        },
    );
    // No pop and no seam between windows; the elbow's swivel (a null space of the wrist
    // target, settled by the weak posture pull) agrees within a few centimetres.
    for s in [&whole, &windows] {
        for f in 1..60 {
            let (p0, _) =
                c.sk.forward(&s.rotations[(f - 1) * 4..f * 4], s.roots[f - 1]);
            let (p1, _) = c.sk.forward(&s.rotations[f * 4..(f + 1) * 4], s.roots[f]);
            let jump = (p1[2] - p0[2]).length();
            assert!(jump < 0.01, "elbow jumps {jump} m at frame {f}");
            assert!(wrist_error(&c, s, f) < 5e-3);
        }
    }
    for f in 0..60 {
        let (a, _) =
            c.sk.forward(&whole.rotations[f * 4..(f + 1) * 4], whole.roots[f]);
        let (b, _) =
            c.sk.forward(&windows.rotations[f * 4..(f + 1) * 4], windows.roots[f]);
        assert!(
            (a[2] - b[2]).length() < 0.03,
            "frame {f}: windows differ by {}",
            (a[2] - b[2]).length()
        );
    }
}

#[test]
fn fixed_joints_keep_their_rotation_and_bad_input_is_refused() {
    let mut c = Case::new(4, 100.0, |_| Vec3::new(0.2, 0.4, 0.0));
    c.spec.fixed[2] = true;
    let s = c.solve(None, &MotionOptions::default());
    for f in 0..4 {
        assert_eq!(s.rotations[f * 4 + 2], Quat::IDENTITY);
    }
    c.weights[1] = f32::NAN;
    let pr = MotionProblem {
        targets: &c.targets,
        target_weights: &c.weights,
        reference_rotations: &c.rot,
        reference_roots: &c.root,
        init_rotations: &c.rot,
        init_roots: &c.root,
        dynamics_rotations: &c.rot,
        dynamics_roots: &c.root,
    };
    let err = solve_motion(
        &c.sk,
        &c.spec,
        &pr,
        Obstacles {
            furniture: None,
            floor: None,
        },
        &MotionOptions::default(),
    );
    assert!(matches!(err, Err(Error::Input(_))));
}

#[test]
fn the_result_does_not_depend_on_the_thread_count() {
    let (lo, hi) = (Vec3::new(0.35, -0.5, -0.5), Vec3::new(1.0, -0.01, 0.5));
    let scene = boxed(lo, hi);
    let c = Case::new(30, 100.0, |f| {
        Vec3::new(0.4, 0.1 * (f as f32 * 0.2).sin(), 0.2)
    });
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| c.solve(Some(&scene), &MotionOptions::default()))
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn gradient_matches_finite_differences() {
    // The normal equations' right-hand side is minus half the cost gradient.
    let (lo, hi) = (Vec3::new(0.35, -0.5, -0.5), Vec3::new(1.0, -0.01, 0.5));
    let scene = boxed(lo, hi);
    let mut c = Case::new(6, 100.0, |f| Vec3::new(0.4, 0.3, 0.1 * f as f32));
    // The elbow turns about x and z only: its y unknown may not move.
    let pi = std::f32::consts::PI;
    let (mut lo_lim, mut hi_lim) = (c.sk.limits().lower.to_vec(), c.sk.limits().upper.to_vec());
    lo_lim[2] = Vec3::new(-pi / 2.0, 0.0, -pi / 2.0);
    hi_lim[2] = Vec3::new(pi / 2.0, 0.0, pi / 2.0);
    let limits = JointLimits {
        lower: lo_lim,
        upper: hi_lim,
    };
    c.sk = Skeleton::new(c.sk.parents().to_vec(), c.sk.offsets().to_vec(), limits).unwrap();
    for f in 0..6 {
        c.rot[f * 4 + 1] = Quat::from_rotation_z(0.3 * f as f32) * Quat::from_rotation_y(0.5);
        c.rot[f * 4 + 2] = Quat::from_rotation_x(0.2 * f as f32);
    }
    let m = Model::new(&c.sk, &c.spec.fixed);
    let samples = collide::samples(&c.spec.capsules, &m.offsets, 0.04);
    let opts = MotionOptions::default();
    let t = Terms {
        m: &m,
        samples: &samples,
        scene: Some(&scene),
        floor: None,
        opts: &opts,
        lever: levers(&m),
    };
    let grp = groups(&m, &t.lever);
    let poses: Vec<Pose> = (0..6)
        .map(|f| {
            m.pose(
                &c.rot[f * 4..(f + 1) * 4],
                Vec3::new(0.0, 0.05 * f as f32, 0.0),
            )
        })
        .collect();
    let refs: Vec<Pose> = (0..6)
        .map(|_| m.pose(&[Quat::IDENTITY; 4], Vec3::ZERO))
        .collect();
    // A dynamics motion other than the reference: the temporal terms follow it.
    let dynamics: Vec<Pose> = (0..6)
        .map(|f| {
            let q = Quat::from_rotation_z(0.1 * f as f32);
            m.pose(
                &[q, Quat::IDENTITY, q, Quat::IDENTITY],
                Vec3::new(0.0, 0.01 * f as f32, 0.0),
            )
        })
        .collect();
    let targets: Vec<Vec<Target>> = (0..6).map(|f| vec![(3, dv(c.targets[f]), 100.0)]).collect();
    let span = (0, 1, 6);
    let (_, systems) = frame_systems(&t, &poses[1..], &refs[1..], &targets[1..], None);
    // The furniture hits the cost finds, handed to the linearisation of the same poses, give
    // its systems bit for bit (the solve reuses them instead of querying again).
    let (_, hits) = terms::frame_cost_hits(&t, &poses, &refs, &targets);
    assert!(
        hits.iter().any(|h| !h.is_empty()),
        "the arm must touch the box"
    );
    let (_, fresh) = frame_systems(&t, &poses, &refs, &targets, None);
    let (_, again) = frame_systems(&t, &poses, &refs, &targets, Some(&hits));
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (x, y) in fresh.iter().zip(&again) {
        assert_eq!(bits(&x.h), bits(&y.h));
        assert_eq!(bits(&x.b), bits(&y.b));
    }
    let offs: Vec<_> = (0..6)
        .map(|f| frame_offsets(&m, &grp, &poses[f], &dynamics[f]))
        .collect();
    let n = m.n;
    let mut band = Band::zeros(5, n);
    let mut b = vec![0.0; 5 * n];
    for (f, s) in systems.iter().enumerate() {
        band.diag[f] = s.h.clone();
        b[f * n..(f + 1) * n].copy_from_slice(&s.b);
    }
    temporal(
        &grp,
        &offs,
        1,
        temporal_weights(&opts),
        Some((&mut band, &mut b)),
    );
    // The band over the movable unknowns alone (what the solve factors) holds the full
    // band's rows and columns of them, bit for bit.
    let act: Vec<usize> = (0..n).filter(|&v| m.movable[v]).collect();
    let na = act.len();
    assert!(na < n, "the arm has unknowns that may not move");
    let mut part = Band::over(5, n, &act);
    let mut b2 = vec![0.0; 5 * n];
    for (f, s) in systems.iter().enumerate() {
        part.set_diag(f, &s.h, n, &act);
        b2[f * n..(f + 1) * n].copy_from_slice(&s.b);
    }
    temporal(
        &grp,
        &offs,
        1,
        temporal_weights(&opts),
        Some((&mut part, &mut b2)),
    );
    assert_eq!(
        b2.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        b.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
    );
    for f in 0..5 {
        let blocks = [
            (&part.diag[f], &band.diag[f]),
            (&part.sub1[f], &band.sub1[f]),
            (&part.sub2[f], &band.sub2[f]),
        ];
        for (p, full) in blocks {
            for (i, &r) in act.iter().enumerate() {
                for (j, &c) in act.iter().enumerate() {
                    assert_eq!(
                        p[i * na + j].to_bits(),
                        full[r * n + c].to_bits(),
                        "frame {f} ({r}, {c})"
                    );
                }
            }
        }
    }
    let base = window_cost(&t, &grp, &poses, (&refs, &dynamics), &targets, span);
    let h = 1e-6;
    for i in 0..5 * n {
        let mut dx = vec![0.0; n];
        dx[i % n] = h;
        let mut pp = poses.clone();
        pp[1 + i / n] = m.apply(&poses[1 + i / n], &dx);
        dx[i % n] = -h;
        let mut pm = poses.clone();
        pm[1 + i / n] = m.apply(&poses[1 + i / n], &dx);
        let g = (window_cost(&t, &grp, &pp, (&refs, &dynamics), &targets, span)
            - window_cost(&t, &grp, &pm, (&refs, &dynamics), &targets, span))
            / (2.0 * h);
        let tol = 1e-3 * (1.0 + g.abs()) + 1e-6 * base;
        assert!(
            (g + 2.0 * b[i]).abs() < tol,
            "unknown {i}: finite difference {g}, normal equations {}",
            -2.0 * b[i]
        );
    }
}

#[test]
fn a_pop_in_the_reference_passes_only_when_the_dynamics_motion_has_it() {
    // Frame 20's reference (posture) pose turns the elbow by 0.8 rad, no target holds the arm.
    // With the reference as the dynamics motion the pop is kept (the source's own motion);
    // with a still dynamics motion the output eases in and out of it instead.
    let mut c = Case::new(40, 0.0, |_| Vec3::ZERO);
    let popped = {
        let mut r = c.rot.clone();
        r[20 * 4 + 1] = Quat::from_rotation_z(0.8);
        r
    };
    c.init = popped.clone();
    let still = c.rot.clone();
    let opts = MotionOptions::default();
    let largest_step = |dynamics: &[Quat]| {
        let pr = MotionProblem {
            targets: &c.targets,
            target_weights: &c.weights,
            reference_rotations: &popped,
            reference_roots: &c.root,
            init_rotations: &popped,
            init_roots: &c.root,
            dynamics_rotations: dynamics,
            dynamics_roots: &c.root,
        };
        let obstacles = Obstacles {
            furniture: None,
            floor: None,
        };
        let s = solve_motion(&c.sk, &c.spec, &pr, obstacles, &opts).unwrap();
        (1..40)
            .map(|f| {
                let (p0, _) =
                    c.sk.forward(&s.rotations[(f - 1) * 4..f * 4], s.roots[f - 1]);
                let (p1, _) = c.sk.forward(&s.rotations[f * 4..(f + 1) * 4], s.roots[f]);
                (p1[3] - p0[3]).length()
            })
            .fold(0.0f32, f32::max)
    };
    let kept = largest_step(&popped);
    let eased = largest_step(&still);
    assert!(kept > 0.15, "the reference's own pop is kept: {kept} m");
    assert!(eased < 0.5 * kept, "eased {eased} m against {kept} m");
}
