//! FK kernel scaling without Python, 1 vs 2 threads, interleaved rounds: 20k poses of a
//! 27-joint tree into preallocated outputs (the kernel alone), or with `fresh` into new
//! outputs per call (as the binding does).
//! `cargo run --release -p manipret-core --example fk_scaling [fresh]`.
use glam::{Quat, Vec3};
use manipret_core::{JointLimits, Skeleton};
use std::time::Instant;

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    let (j, f, rounds) = (27usize, 20_000usize, 41);
    let parents: Vec<i32> = (0..j as i32)
        .map(|i| if i == 0 { -1 } else { (i - 1) / 2 })
        .collect();
    let offsets: Vec<Vec3> = (0..j)
        .map(|i| Vec3::new(0.1, i as f32 * 0.01, 0.05))
        .collect();
    let lim = JointLimits {
        lower: vec![Vec3::splat(-3.2); j],
        upper: vec![Vec3::splat(3.2); j],
    };
    let sk = Skeleton::new(parents, offsets, lim).unwrap();
    let mut s = 1u64;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32 - 0.5
    };
    let rot: Vec<f32> = (0..f * j)
        .flat_map(|_| {
            Quat::from_xyzw(rnd(), rnd(), rnd(), rnd())
                .normalize()
                .to_array()
        })
        .collect();
    let root: Vec<f32> = (0..3 * f).map(|_| rnd()).collect();
    let pools: Vec<_> = (1..=2)
        .map(|n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
        })
        .collect();
    let (mut p, mut g) = (vec![0f32; 3 * f * j], vec![0f32; 4 * f * j]);
    let mode = std::env::args().nth(1).unwrap_or_default();
    let mut t = [Vec::new(), Vec::new()];
    for _ in 0..rounds {
        for (k, pool) in pools.iter().enumerate() {
            let t0 = Instant::now();
            if mode == "fresh" {
                let (mut p2, mut g2) = (
                    Vec::<f32>::with_capacity(3 * f * j),
                    Vec::<f32>::with_capacity(4 * f * j),
                );
                unsafe {
                    p2.set_len(3 * f * j);
                    g2.set_len(4 * f * j)
                };
                pool.install(|| sk.forward_batch_flat(&rot, &root, &mut p2, &mut g2))
                    .unwrap();
                std::hint::black_box((&p2, &g2));
            } else {
                pool.install(|| sk.forward_batch_flat(&rot, &root, &mut p, &mut g))
                    .unwrap();
            }
            t[k].push(t0.elapsed().as_secs_f64());
        }
    }
    let ratios: Vec<f64> = t[0].iter().zip(&t[1]).map(|(a, b)| a / b).collect();
    let mut r = ratios.clone();
    let (m1, m2) = (median(&mut t[0].clone()), median(&mut t[1].clone()));
    let mn = |v: &[f64]| v.iter().cloned().fold(f64::INFINITY, f64::min);
    println!(
        "{mode:5} t1 med {:.2} ms min {:.2}; t2 med {:.2} ms min {:.2}; x{:.2} (medians), per-round x{:.2}, mins x{:.2}",
        m1 * 1e3, mn(&t[0]) * 1e3, m2 * 1e3, mn(&t[1]) * 1e3, m1 / m2, median(&mut r), mn(&t[0]) / mn(&t[1])
    );
}
