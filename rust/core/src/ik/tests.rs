//! Tests of the prioritised IK.

use super::analytic::horn;
use super::*;
use crate::skeleton::{euler_to_quat, JointLimits};

/// Root, spine, an arm (shoulder, elbow hinge about y, wrist end site) and a leg (hip,
/// knee hinge about x, ankle end site).
fn body() -> Skeleton {
    let pi = std::f32::consts::PI;
    let parents = vec![-1, 0, 1, 2, 3, 0, 5, 6];
    let offsets = vec![
        Vec3::ZERO,
        Vec3::new(0.0, 0.3, 0.0),
        Vec3::new(0.2, 0.2, 0.0),
        Vec3::new(0.3, 0.0, 0.0),
        Vec3::new(0.25, 0.0, 0.0),
        Vec3::new(0.1, -0.05, 0.0),
        Vec3::new(0.0, -0.45, 0.0),
        Vec3::new(0.0, -0.45, 0.0),
    ];
    let lo = vec![
        Vec3::splat(-pi),
        Vec3::splat(-0.4),
        Vec3::new(-1.5, -2.0, -1.7),
        Vec3::new(-1.6, -2.6, 0.0),
        Vec3::ZERO,
        Vec3::new(-2.2, -0.7, -0.4),
        Vec3::ZERO,
        Vec3::ZERO,
    ];
    let hi = vec![
        Vec3::splat(pi),
        Vec3::splat(0.5),
        Vec3::new(1.5, 0.8, 1.5),
        Vec3::new(1.6, 0.0, 0.0),
        Vec3::ZERO,
        Vec3::new(0.5, 0.7, 0.9),
        Vec3::new(2.5, 0.0, 0.0),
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

fn rest(n: usize, j: usize) -> (Vec<Quat>, Vec<Vec3>) {
    (
        vec![Quat::IDENTITY; n * j],
        vec![Vec3::new(0.0, 1.0, 0.0); n],
    )
}

fn solve(sk: &Skeleton, spec: &IkSpec, pos: &[Vec3], w: &[f32], n: usize) -> Result<IkSolution> {
    let (rot, root) = rest(n, sk.len());
    solve_from(sk, spec, pos, w, &rot, &root)
}

/// Solve from (and toward) the given pose.
fn solve_from(
    sk: &Skeleton,
    spec: &IkSpec,
    pos: &[Vec3],
    w: &[f32],
    rot: &[Quat],
    root: &[Vec3],
) -> Result<IkSolution> {
    let pr = IkProblems {
        positions: pos,
        position_weights: w,
        orientations: &[],
        orientation_weights: &[],
        reference_rotations: rot,
        reference_roots: root,
        init_rotations: rot,
        init_roots: root,
    };
    solve_ik(sk, spec, &pr, &IkOptions::default())
}

fn spec(joints: Vec<usize>, prios: Vec<u32>) -> IkSpec {
    IkSpec {
        position_joints: joints,
        position_priorities: prios,
        limbs: vec![[2, 3, 4], [5, 6, 7]],
        ..Default::default()
    }
}

/// Targets from a pose inside the limits are reached, and the limits hold.
#[test]
fn reaches_targets_of_a_pose_within_limits() {
    let sk = body();
    let e = [
        Vec3::new(0.3, 1.0, 0.1),
        Vec3::new(0.2, -0.1, 0.1),
        Vec3::ZERO,
        Vec3::new(0.4, -0.9, -0.6),
        Vec3::new(0.3, -1.2, 0.0),
        Vec3::ZERO,
        Vec3::new(-1.0, 0.3, 0.2),
        Vec3::new(1.2, 0.0, 0.0),
        Vec3::ZERO,
    ];
    let rot: Vec<Quat> = (0..sk.len()).map(|k| euler_to_quat(e[k.min(8)])).collect();
    let (p, _) = sk.forward(&rot, Vec3::new(0.1, 0.9, -0.2));
    let s = spec(vec![0, 4, 7], vec![0, 0, 0]);
    let out = solve(&sk, &s, &[p[0], p[4], p[7]], &[1.0; 3], 1).unwrap();
    for r in &out.position_residuals {
        assert!(*r < 1e-3, "residuals {:?}", out.position_residuals);
    }
    for k in 0..sk.len() {
        assert!(sk.limits().violation(k, out.rotations[k]) < 1e-4);
    }
    assert_eq!(out.rotations[4], Quat::IDENTITY);
}

/// A seated pose: the hand is on top, the root and the foot one level below. The foot's
/// target needs a bent knee, which the LM cannot start from a straight leg (it would drag
/// the root toward the foot instead): the analytic stage bends it, and the root stays.
#[test]
fn lower_level_root_and_foot_hold_while_the_hand_reaches() {
    let sk = body();
    let root = Vec3::new(0.0, 1.0, 0.0);
    let hand = Vec3::new(0.5, 1.2, 0.3);
    let foot = Vec3::new(0.1, 0.5, 0.45);
    let s = spec(vec![4, 0, 7], vec![0, 1, 1]);
    let out = solve(&sk, &s, &[hand, root, foot], &[1.0; 3], 1).unwrap();
    for r in &out.position_residuals {
        assert!(*r < 1e-3, "residuals {:?}", out.position_residuals);
    }
}

/// Joints fixed on request keep their start rotation; the others reach.
#[test]
fn fixed_joints_keep_their_start_rotation() {
    let sk = body();
    let mut s = spec(vec![0, 4], vec![0, 1]);
    s.fixed = vec![false, true, false, false, false, true, true, true];
    let (mut rot, root) = rest(1, sk.len());
    rot[1] = euler_to_quat(Vec3::new(0.3, -0.2, 0.1));
    rot[6] = euler_to_quat(Vec3::new(1.0, 0.0, 0.0));
    let (p, _) = sk.forward(&rot, root[0]);
    let hand = p[4] + Vec3::new(0.0, 0.1, 0.1);
    let out = solve_from(&sk, &s, &[p[0], hand], &[1.0, 1.0], &rot, &root).unwrap();
    for k in [1, 5, 6, 7] {
        assert!(
            out.rotations[k].angle_between(rot[k]) < 1e-5,
            "joint {k} moved"
        );
    }
    assert!(
        out.position_residuals[1] < 1e-3,
        "{:?}",
        out.position_residuals
    );
}

/// A conflicting low-priority target never pulls the high-priority one off.
#[test]
fn lower_priority_cannot_pull_higher_off() {
    let sk = body();
    let hand = Vec3::new(0.5, 1.2, 0.3);
    let far = Vec3::new(-2.0, 3.0, 2.0);
    let s = spec(vec![4, 4], vec![0, 1]);
    let out = solve(&sk, &s, &[hand, far], &[1.0, 1.0], 1).unwrap();
    assert!(
        out.position_residuals[0] < 1e-3,
        "{:?}",
        out.position_residuals
    );
    // Swapped priorities: now the far one wins as much as it can.
    let s = spec(vec![4, 4], vec![1, 0]);
    let out2 = solve(&sk, &s, &[hand, far], &[1.0, 1.0], 1).unwrap();
    assert!(out2.position_residuals[1] < out.position_residuals[1]);
}

#[test]
fn weight_zero_disables_and_batch_is_per_problem() {
    let sk = body();
    let s = spec(vec![4], vec![0]);
    let t = [Vec3::new(0.5, 1.2, 0.3), Vec3::new(0.5, 1.2, 0.3)];
    let out = solve(&sk, &s, &t, &[1.0, 0.0], 2).unwrap();
    assert!(out.position_residuals[0] < 1e-3);
    assert_eq!(out.iterations[1], 0);
    assert_eq!(out.roots[1], Vec3::new(0.0, 1.0, 0.0));
    let single = solve(&sk, &s, &t[..1], &[1.0], 1).unwrap();
    assert_eq!(single.rotations[..], out.rotations[..sk.len()]);
}

#[test]
fn rejects_non_finite_targets() {
    let sk = body();
    let s = spec(vec![4], vec![0]);
    let err = solve(&sk, &s, &[Vec3::new(f32::NAN, 0.0, 0.0)], &[1.0], 1).unwrap_err();
    assert!(matches!(err, Error::Input(m) if m.contains("joint 4")));
}

/// Random poses inside the limits: hand, foot and root targets are reached from the rest
/// pose, and `JointLimits::violation` stays below 1e-4 rad.
#[test]
fn random_poses_are_reached_within_limits() {
    let sk = body();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = |lo: f32, hi: f32| {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        lo + (hi - lo) * ((state >> 40) as f32 / (1u64 << 24) as f32)
    };
    let n = 64;
    let mut pos = Vec::new();
    for _ in 0..n {
        let rot: Vec<Quat> = (0..sk.len())
            .map(|k| {
                let (lo, hi) = (sk.limits().lower[k], sk.limits().upper[k]);
                let cap = std::f32::consts::FRAC_PI_2 - 0.05;
                let e = if k == 0 {
                    Vec3::new(uniform(-0.3, 0.3), uniform(-3.1, 3.1), uniform(-0.3, 0.3))
                } else {
                    Vec3::new(
                        uniform(lo.x, hi.x),
                        uniform(lo.y.max(-cap), hi.y.min(cap)),
                        uniform(lo.z, hi.z),
                    )
                };
                euler_to_quat(e)
            })
            .collect();
        let root = Vec3::new(uniform(-1.0, 1.0), uniform(0.7, 1.1), uniform(-1.0, 1.0));
        let (p, _) = sk.forward(&rot, root);
        pos.extend([p[0], p[4], p[7]]);
    }
    let s = spec(vec![0, 4, 7], vec![0, 0, 0]);
    let out = solve(&sk, &s, &pos, &vec![1.0; 3 * n], n).unwrap();
    let within = out.position_residuals.iter().filter(|&&r| r < 1e-3).count();
    assert!(
        within as f32 >= 0.99 * (3 * n) as f32,
        "{within} of {}",
        3 * n
    );
    for (i, q) in out.rotations.iter().enumerate() {
        assert!(sk.limits().violation(i % sk.len(), *q) <= 1e-4);
    }
}

#[test]
fn horn_recovers_a_rotation() {
    let r = DQuat::from_euler(EulerRot::ZYX, 2.5, 0.3, -0.4);
    let pts = [DVec3::X, DVec3::Y, DVec3::Z, DVec3::new(1.0, 2.0, -1.0)];
    let mut h = [[0.0; 3]; 3];
    for a in pts {
        let b = r * a;
        for i in 0..3 {
            for j in 0..3 {
                h[i][j] += a[i] * b[j];
            }
        }
    }
    let q = horn(&h).unwrap();
    assert!(q.dot(r).abs() > 1.0 - 1e-9);
}

/// A step from factors cached by earlier steps of the same rows (other damping, held values,
/// posture scale and masks) has the bits of a step that finds its factors afresh.
#[test]
fn cached_step_factors_give_the_same_bits() {
    let sk = body();
    let model = Model::new(&sk, &[]);
    let ctx = Solver {
        m: &model,
        opts: IkOptions::default(),
        limbs: Vec::new(),
    };
    let n = model.n;
    let mut state = 7u64;
    let mut rnd = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    // Three levels of 6, 0 and 9 rows.
    let levels: Vec<(Vec<f64>, Vec<f64>)> = [6, 0, 9]
        .iter()
        .map(|&m| {
            let jac = (0..m * n).map(|_| rnd()).collect();
            (jac, (0..m).map(|_| rnd()).collect())
        })
        .collect();
    let posture: Vec<f64> = (0..n).map(|_| rnd()).collect();
    let mut masks = vec![model.movable.clone()];
    for k in [3, 5, 8] {
        let mut f = masks[masks.len() - 1].clone();
        f[k.min(n - 1)] = false;
        masks.push(f);
    }
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let mut cache = Vec::new();
    let mut steps = 0;
    for lambda in [1e-2, 1e-1, 1.0] {
        for (i, free) in masks.iter().enumerate().rev() {
            for scale in [1.0, 0.3, 0.0] {
                let d0: Vec<f64> = (0..n).map(|c| if free[c] { 0.0 } else { rnd() }).collect();
                let a = ctx.step(&levels, free, &d0, lambda, &posture, scale, &mut cache);
                let b = ctx.step(&levels, free, &d0, lambda, &posture, scale, &mut Vec::new());
                assert_eq!(
                    bits(&a),
                    bits(&b),
                    "mask {i}, lambda {lambda}, scale {scale}"
                );
                steps += 1;
            }
        }
    }
    assert_eq!(
        cache.len(),
        masks.len(),
        "one entry per mask ({steps} steps)"
    );
}
