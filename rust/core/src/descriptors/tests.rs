//! Unit tests of the relationship descriptors (encode, transfer, masks, bad input).

use super::*;

/// A grid of samples on the plane y = 0 (normal +Y) and a wall x = 1 (normal −X).
fn scene() -> (Vec<Vec3>, Vec<Mat3>, Vec<Vec3>, Vec<u32>) {
    let (mut p, mut f, mut n, mut part) = (vec![], vec![], vec![], vec![]);
    for a in 0..10 {
        for b in 0..10 {
            p.push(Vec3::new(a as f32 * 0.1, 0.0, b as f32 * 0.1));
            f.push(Mat3::from_cols(Vec3::X, Vec3::NEG_Z, Vec3::Y));
            n.push(Vec3::Y);
            part.push(0);
            p.push(Vec3::new(1.0, a as f32 * 0.1, b as f32 * 0.1));
            f.push(Mat3::from_cols(Vec3::Z, Vec3::Y, Vec3::NEG_X));
            n.push(Vec3::NEG_X);
            part.push(1);
        }
    }
    (p, f, n, part)
}

fn joints() -> Vec<Vec3> {
    vec![
        Vec3::new(0.3, 0.2, 0.4),
        Vec3::new(0.9, 0.5, 0.5),
        Vec3::new(0.5, 0.0, 0.5), // on a sample
        Vec3::new(0.55, 1.0, 0.45),
    ]
}

#[test]
fn identity_transfer_gives_back_the_joints() {
    let (p, f, n, part) = scene();
    let js = joints();
    let samples = Samples {
        positions: &p,
        frames: &f,
        normals: &n,
        mask: None,
        parts: Some(&part),
    };
    let d = Descriptors::encode(&js, js.len(), samples, DescriptorParams::default()).unwrap();
    let back = d.transfer(&p, &f).unwrap();
    for (a, b) in js.iter().zip(&back) {
        assert!((*a - *b).length() < 1e-5, "{a} vs {b}");
    }
    for row in 0..js.len() {
        let w: f32 = d.weights[d.indptr[row]..d.indptr[row + 1]].iter().sum();
        assert!((w - 1.0).abs() < 1e-5);
        let sh: f32 = d.part_share[row * 2..row * 2 + 2].iter().sum();
        assert!((sh - 1.0).abs() < 1e-5);
    }
    // The joint near the wall leans on the wall, the one near the floor on the floor.
    assert!(d.part_share[2 + 1] > 0.5);
    assert!(d.part_share[0] > 0.5);
    assert!(d.nearest_distance[2] < 1e-6);
}

#[test]
fn rigid_motion_moves_joints_rigidly() {
    let (p, f, n, _) = scene();
    let js = joints();
    let samples = Samples {
        positions: &p,
        frames: &f,
        normals: &n,
        mask: None,
        parts: None,
    };
    let d = Descriptors::encode(&js, js.len(), samples, DescriptorParams::default()).unwrap();
    let q = Mat3::from_axis_angle(Vec3::new(1.0, 2.0, 0.5).normalize(), 0.7);
    let t = Vec3::new(0.3, -1.0, 2.0);
    let p2: Vec<Vec3> = p.iter().map(|s| q * *s + t).collect();
    let f2: Vec<Mat3> = f.iter().map(|r| q * *r).collect();
    let moved = d.transfer(&p2, &f2).unwrap();
    for (a, b) in js.iter().zip(&moved) {
        assert!((q * *a + t - *b).length() < 1e-5);
    }
}

#[test]
fn tangent_plane_joint_falls_back_to_fade() {
    // A joint in the plane of a flat patch: every w_normal is 0.
    let p = vec![Vec3::ZERO, Vec3::new(0.1, 0.0, 0.0)];
    let f = vec![Mat3::from_cols(Vec3::X, Vec3::NEG_Z, Vec3::Y); 2];
    let n = vec![Vec3::Y; 2];
    let js = vec![Vec3::new(-0.05, 0.0, 0.0)];
    let samples = Samples {
        positions: &p,
        frames: &f,
        normals: &n,
        mask: None,
        parts: None,
    };
    let d = Descriptors::encode(&js, 1, samples, DescriptorParams::default()).unwrap();
    assert!(d.fallback[0]);
    let back = d.transfer(&p, &f).unwrap();
    assert!((back[0] - js[0]).length() < 1e-6);
}

#[test]
fn mask_excludes_samples() {
    let (p, f, n, _) = scene();
    let js = joints();
    let mut mask = vec![true; p.len()];
    for m in mask.iter_mut().step_by(3) {
        *m = false;
    }
    let samples = Samples {
        positions: &p,
        frames: &f,
        normals: &n,
        mask: Some(&mask),
        parts: None,
    };
    let d = Descriptors::encode(&js, js.len(), samples, DescriptorParams::default()).unwrap();
    assert!(d.indices.iter().all(|&i| mask[i as usize]));
    // Unmatched target samples may hold garbage.
    let mut p2 = p.clone();
    let mut f2 = f.clone();
    p2[0] = Vec3::NAN;
    f2[0] = Mat3::ZERO;
    let back = d.transfer(&p2, &f2).unwrap();
    for (a, b) in js.iter().zip(&back) {
        assert!((*a - *b).length() < 1e-5);
    }
}

#[test]
fn rejects_bad_input() {
    let (p, f, n, _) = scene();
    let js = joints();
    let s = Samples {
        positions: &p,
        frames: &f,
        normals: &n,
        mask: None,
        parts: None,
    };
    let bad_h = DescriptorParams {
        body_height: 0.0,
        fade_fraction: 0.1,
    };
    assert!(Descriptors::encode(&js, 4, s, bad_h).is_err());
    assert!(Descriptors::encode(&js, 3, s, DescriptorParams::default()).is_err());
    let mut f2 = f.clone();
    f2[5] = Mat3::from_diagonal(Vec3::splat(2.0));
    let s2 = Samples { frames: &f2, ..s };
    assert!(Descriptors::encode(&js, 4, s2, DescriptorParams::default()).is_err());
    let none = vec![false; p.len()];
    let s3 = Samples {
        mask: Some(&none),
        ..s
    };
    assert!(Descriptors::encode(&js, 4, s3, DescriptorParams::default()).is_err());
    let d = Descriptors::encode(&js, 4, s, DescriptorParams::default()).unwrap();
    assert!(d.transfer(&p[1..], &f[1..]).is_err());
}

#[test]
fn frames_are_independent_of_batching() {
    let (p, f, n, _) = scene();
    let mut js = Vec::new();
    for k in 0..50 {
        for j in joints() {
            js.push(j + Vec3::splat(k as f32 * 0.01));
        }
    }
    let s = Samples {
        positions: &p,
        frames: &f,
        normals: &n,
        mask: None,
        parts: None,
    };
    let all = Descriptors::encode(&js, 4, s, DescriptorParams::default()).unwrap();
    let one = Descriptors::encode(&js[80..84], 4, s, DescriptorParams::default()).unwrap();
    let (a, b) = (all.indptr[80], all.indptr[84]);
    assert_eq!(&all.weights[a..b], &one.weights[..]);
    assert_eq!(&all.indices[a..b], &one.indices[..]);
}
