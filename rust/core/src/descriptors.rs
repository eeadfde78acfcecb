//! Relationship descriptors (Al-Asqhar, Komura, Choi, SCA 2013; DESIGN.md §3.5).
//!
//! A joint `p_j` is described against the sample points `s_i` (frame `R_i`, columns tangent,
//! bitangent, normal; normal `n_i`) of a scene:
//!
//! - offset in the sample's frame `r_ij = R_iᵀ (p_j − s_i)`, distance `ρ_ij = |p_j − s_i|`;
//! - weight `w_ij = w_normal · w_fade`, `w_normal = |n_i · (p_j − s_i)| / ρ_ij`;
//!   `w_fade` is the smoothstep fall-off `(1 − t)² (1 + 2t)`, `t = (ρ_ij − r1) / (r2 − r1)`,
//!   so it is 1 at `r1 = min_i ρ_ij`, 0 at `r2 = r1 + fade_fraction · body_height`, and has
//!   zero slope at both ends (a sample crossing `r2` between frames enters without a jump);
//! - samples with `ρ_ij ≥ r2` are skipped; the remaining weights are normalised to sum 1.
//!
//! Transfer to corresponding target samples: `p'_j = Σ_i w_ij (s'_i + R'_i r_ij)`.
//!
//! Degenerate cases, each with a documented fallback:
//! - `ρ_ij < RHO_EPS` (the joint sits on the sample): `w_normal = 1`;
//! - every nearby sample sees the joint in its tangent plane (`Σ w_normal·w_fade ≤
//!   NORMAL_EPS · Σ w_fade`): the weights fall back to `w_fade` alone (the joint is then still
//!   carried along by its nearest samples), and the joint is flagged in `fallback`.
//!
//! Samples outside the `mask` (for example source samples with no target counterpart) do not
//! exist for the descriptor: they play no part in `r1`, the weights or the normalisation.
//!
//! Storage is sparse, one CSR row per (frame, joint): a sample index and a weight per entry
//! (8 bytes). The offsets `r_ij` are not stored: they follow exactly from the joint and the
//! sample kept with the descriptors, and transfer recomputes them (`R'_i R_iᵀ (p_j − s_i)`),
//! which is cheaper than reading them back. The nearest-sample search is a brute-force pass over
//! the usable samples (`O(F · J · S)`, vectorisable, grouped by part), parallel over frames; the
//! output does not depend on the number of threads.

use glam::{DVec3, Mat3, Vec3};
use rayon::prelude::*;

use crate::error::{Error, Result};

/// Below this distance (m) a joint is on its sample and the normal weight is 1.
pub const RHO_EPS: f32 = 1e-6;
/// Relative threshold under which the normal weights are all considered zero.
pub const NORMAL_EPS: f64 = 1e-6;
/// Frames must be orthonormal to this tolerance (max |RᵀR − I| entry).
pub const FRAME_TOL: f32 = 1e-3;

/// Parameters of the weights.
#[derive(Debug, Clone, Copy)]
pub struct DescriptorParams {
    /// Body height (m) of the character; sets the fade width.
    pub body_height: f32,
    /// Fade width as a fraction of the body height (the design's 0.1).
    pub fade_fraction: f32,
}

impl Default for DescriptorParams {
    fn default() -> Self {
        DescriptorParams {
            body_height: 1.75,
            fade_fraction: 0.1,
        }
    }
}

/// Scene samples as the descriptors see them.
#[derive(Debug, Clone, Copy)]
pub struct Samples<'a> {
    pub positions: &'a [Vec3],
    /// Columns tangent, bitangent, normal.
    pub frames: &'a [Mat3],
    pub normals: &'a [Vec3],
    /// `true` for usable samples; `None` means all.
    pub mask: Option<&'a [bool]>,
    /// Part index of each sample; `None` means one part (0).
    pub parts: Option<&'a [u32]>,
}

/// Encoded descriptors of `F` frames × `J` joints against `S` samples.
#[derive(Debug, Clone)]
pub struct Descriptors {
    pub n_frames: usize,
    pub n_joints: usize,
    pub n_samples: usize,
    pub n_parts: usize,
    /// `F·J + 1` row starts; row `f·J + j` holds the samples of joint `j` in frame `f`.
    pub indptr: Vec<usize>,
    /// Sample index of each entry.
    pub indices: Vec<u32>,
    /// Normalised weight of each entry (each row sums to 1).
    pub weights: Vec<f32>,
    /// `r1` per (frame, joint), m.
    pub nearest_distance: Vec<f32>,
    /// Index of the nearest usable sample per (frame, joint).
    pub nearest_index: Vec<u32>,
    /// Share of the joint's weight carried by each part, `F·J·P`, rows sum to 1.
    pub part_share: Vec<f32>,
    /// Distance (m) to the nearest usable sample of each part, `F·J·P` (∞ if the part has none).
    pub part_distance: Vec<f32>,
    /// Joints whose weights fell back to fade only, `F·J`.
    pub fallback: Vec<bool>,
    /// The usable-sample mask used at encode time (length `S`).
    pub mask: Vec<bool>,
    /// The encoded joint positions, `F·J` (m).
    joints: Vec<Vec3>,
    /// Source sample positions (`S`).
    samples: Vec<Vec3>,
    /// Source sample frames, transposed (`S`; identity for unusable samples).
    frames_t: Vec<Mat3>,
}

fn check_finite3(what: &str, v: &[Vec3]) -> Result<()> {
    match v.iter().position(|p| !p.is_finite()) {
        Some(i) => Err(Error::input(format!("{what}: non-finite value in row {i}"))),
        None => Ok(()),
    }
}

fn check_frame(what: &str, i: usize, r: &Mat3) -> Result<()> {
    if !r.is_finite() {
        return Err(Error::input(format!("{what}: frame {i} is not finite")));
    }
    let e = (r.transpose() * *r - Mat3::IDENTITY).to_cols_array();
    let err = e.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    if err > FRAME_TOL {
        return Err(Error::input(format!(
            "{what}: frame {i} is not orthonormal (|RᵀR − I| = {err:.2e}); columns must be unit tangent, bitangent, normal"
        )));
    }
    Ok(())
}

struct FrameOut {
    counts: Vec<usize>,
    indices: Vec<u32>,
    weights: Vec<f32>,
    nearest_distance: Vec<f32>,
    nearest_index: Vec<u32>,
    part_share: Vec<f32>,
    part_distance: Vec<f32>,
    fallback: Vec<bool>,
}

/// Usable samples packed structure-of-arrays, grouped by part, for the distance pass.
struct Packed {
    idx: Vec<u32>,
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    normal: Vec<Vec3>,
    part: Vec<u32>,
    /// `part_ranges[k]..part_ranges[k + 1]` are the packed samples of part `k`.
    part_ranges: Vec<usize>,
}

fn smooth_fade(t: f32) -> f32 {
    let u = 1.0 - t;
    u * u * (1.0 + 2.0 * t)
}

// Indexed loops over the structure-of-arrays samples vectorise and read plainly.
#[allow(clippy::needless_range_loop)]
fn encode_frame(
    joints: &[Vec3],
    pk: &Packed,
    width: f32,
    d2: &mut Vec<f32>,
    fades: &mut Vec<f32>,
) -> FrameOut {
    let nj = joints.len();
    let n_parts = pk.part_ranges.len() - 1;
    let mut out = FrameOut {
        counts: Vec::with_capacity(nj),
        indices: Vec::new(),
        weights: Vec::new(),
        nearest_distance: Vec::with_capacity(nj),
        nearest_index: Vec::with_capacity(nj),
        part_share: vec![0.0; nj * n_parts],
        part_distance: vec![f32::INFINITY; nj * n_parts],
        fallback: Vec::with_capacity(nj),
    };
    let n = pk.idx.len();
    d2.resize(n, 0.0);
    for (j, p) in joints.iter().enumerate() {
        // Pass 1: squared distances, then the nearest sample per part and overall. Zipped
        // slices and a min-fold let the compiler vectorise both loops.
        let (px, py, pz) = (p.x, p.y, p.z);
        for (((o, x), y), z) in d2.iter_mut().zip(&pk.x).zip(&pk.y).zip(&pk.z) {
            let (dx, dy, dz) = (px - x, py - y, pz - z);
            *o = dx * dx + dy * dy + dz * dz;
        }
        let mut best = usize::MAX;
        for part in 0..n_parts {
            let (a, b) = (pk.part_ranges[part], pk.part_ranges[part + 1]);
            if a == b {
                continue;
            }
            let seg = &d2[a..b];
            let m = seg.iter().fold(f32::INFINITY, |acc, &v| acc.min(v));
            // First index reaching the minimum (lowest sample index within the part).
            let k = a + seg.iter().position(|&v| v == m).unwrap_or(0);
            out.part_distance[j * n_parts + part] = m.sqrt();
            // Ties across parts go to the lower sample index, as a plain argmin would.
            if best == usize::MAX || m < d2[best] || (m == d2[best] && pk.idx[k] < pk.idx[best]) {
                best = k;
            }
        }
        let r1 = d2[best].sqrt();
        let r2 = r1 + width;
        let r2sq = r2 * r2;
        // Pass 2: the samples inside the fade radius, unnormalised weights first.
        let start = out.weights.len();
        fades.clear();
        let (mut sum_w, mut sum_fade) = (0.0f64, 0.0f64);
        for k in 0..n {
            // The nearest sample is always kept, whatever rounding does to r1².
            if d2[k] >= r2sq && k != best {
                continue;
            }
            let rho = d2[k].sqrt();
            let t = ((rho - r1) / width).clamp(0.0, 1.0);
            let fade = smooth_fade(t);
            if fade <= 0.0 {
                continue;
            }
            let d = *p - Vec3::new(pk.x[k], pk.y[k], pk.z[k]);
            let wn = if rho < RHO_EPS {
                1.0
            } else {
                (pk.normal[k].dot(d) / rho).abs().min(1.0)
            };
            let w = wn * fade;
            sum_w += w as f64;
            sum_fade += fade as f64;
            out.indices.push(k as u32); // packed index for now, mapped below
            out.weights.push(w);
            fades.push(fade);
        }
        let fallback = sum_w <= NORMAL_EPS * sum_fade;
        let total = if fallback { sum_fade } else { sum_w };
        let share = &mut out.part_share[j * n_parts..(j + 1) * n_parts];
        for (e, fade) in (start..out.weights.len()).zip(fades.iter()) {
            let k = out.indices[e] as usize;
            let w = if fallback {
                *fade as f64
            } else {
                out.weights[e] as f64
            };
            let w = (w / total) as f32;
            out.weights[e] = w;
            out.indices[e] = pk.idx[k];
            share[pk.part[k] as usize] += w;
        }
        out.counts.push(out.weights.len() - start);
        out.nearest_distance.push(r1);
        out.nearest_index.push(pk.idx[best]);
        out.fallback.push(fallback);
    }
    out
}

/// Check the shapes and parameters of an encode; returns the usable-sample mask and the part
/// of each sample (both length `S`, defaults filled in).
fn check_encode(
    positions: &[Vec3],
    n_joints: usize,
    samples: &Samples<'_>,
    params: &DescriptorParams,
) -> Result<(Vec<bool>, Vec<u32>)> {
    let s = samples.positions.len();
    if samples.frames.len() != s || samples.normals.len() != s {
        return Err(Error::input(format!(
            "descriptors: {s} sample positions but {} frames and {} normals",
            samples.frames.len(),
            samples.normals.len()
        )));
    }
    if n_joints == 0 || positions.len() % n_joints != 0 {
        return Err(Error::input(format!(
            "descriptors: {} joint positions is not a whole number of frames of {n_joints} joints",
            positions.len()
        )));
    }
    if !(params.body_height.is_finite() && params.body_height > 0.0) {
        return Err(Error::input(format!(
            "body_height: {} m is not a positive length",
            params.body_height
        )));
    }
    if !(params.fade_fraction.is_finite() && params.fade_fraction > 0.0) {
        return Err(Error::input(format!(
            "fade_fraction: {} is not a positive number",
            params.fade_fraction
        )));
    }
    let mask: Vec<bool> = match samples.mask {
        Some(m) if m.len() != s => {
            return Err(Error::input(format!(
                "mask: {} entries for {s} samples",
                m.len()
            )))
        }
        Some(m) => m.to_vec(),
        None => vec![true; s],
    };
    let parts: Vec<u32> = match samples.parts {
        Some(p) if p.len() != s => {
            return Err(Error::input(format!(
                "parts: {} entries for {s} samples",
                p.len()
            )))
        }
        Some(p) => p.to_vec(),
        None => vec![0; s],
    };
    check_finite3("positions", positions)?;
    Ok((mask, parts))
}

/// Check the usable samples and pack them by part (stable, so sample order is kept within a
/// part); also returns the transposed frames `R_iᵀ` (`S`; identity for unusable samples).
fn pack_usable(
    samples: &Samples<'_>,
    mask: &[bool],
    parts: &[u32],
    n_parts: usize,
) -> Result<(Packed, Vec<Mat3>)> {
    let s = samples.positions.len();
    let mut frames_t = vec![Mat3::IDENTITY; s];
    let mut usable: Vec<usize> = Vec::new();
    let mut unit_normals = vec![Vec3::ZERO; s];
    for i in (0..s).filter(|&i| mask[i]) {
        if !samples.positions[i].is_finite() {
            return Err(Error::input(format!("samples_pos: row {i} is not finite")));
        }
        check_frame("frames", i, &samples.frames[i])?;
        let nrm = samples.normals[i];
        let len = nrm.length();
        if !(len.is_finite() && len > 1e-6) {
            return Err(Error::input(format!("normals: row {i} is not a direction")));
        }
        unit_normals[i] = nrm / len;
        frames_t[i] = samples.frames[i].transpose();
        usable.push(i);
    }
    if usable.is_empty() {
        return Err(Error::input(format!(
            "descriptors: none of the {s} samples is usable (empty scene or mask all false)"
        )));
    }
    usable.sort_by_key(|&i| parts[i]);
    let mut pk = Packed {
        idx: Vec::with_capacity(usable.len()),
        x: Vec::with_capacity(usable.len()),
        y: Vec::with_capacity(usable.len()),
        z: Vec::with_capacity(usable.len()),
        normal: Vec::with_capacity(usable.len()),
        part: Vec::with_capacity(usable.len()),
        part_ranges: vec![0; n_parts + 1],
    };
    for &i in &usable {
        let sp = samples.positions[i];
        pk.idx.push(i as u32);
        pk.x.push(sp.x);
        pk.y.push(sp.y);
        pk.z.push(sp.z);
        pk.normal.push(unit_normals[i]);
        pk.part.push(parts[i]);
        pk.part_ranges[parts[i] as usize + 1] += 1;
    }
    for k in 0..n_parts {
        pk.part_ranges[k + 1] += pk.part_ranges[k];
    }
    Ok((pk, frames_t))
}

impl Descriptors {
    /// Encode `positions` (`n_frames · n_joints` joints, frame-major, m) against `samples`.
    pub fn encode(
        positions: &[Vec3],
        n_joints: usize,
        samples: Samples<'_>,
        params: DescriptorParams,
    ) -> Result<Descriptors> {
        let (mask, parts) = check_encode(positions, n_joints, &samples, &params)?;
        let n_parts = parts.iter().copied().max().map_or(1, |m| m as usize + 1);
        let (pk, frames_t) = pack_usable(&samples, &mask, &parts, n_parts)?;
        let width = params.fade_fraction * params.body_height;
        let frames: Vec<FrameOut> = positions
            .par_chunks(n_joints)
            .map_init(
                || (Vec::new(), Vec::new()),
                |(d2, fades), joints| encode_frame(joints, &pk, width, d2, fades),
            )
            .collect();
        let mut d = Descriptors::empty(positions, n_joints, &samples, n_parts, mask, frames_t);
        d.append_frames(frames);
        Ok(d)
    }

    /// Descriptors with no row yet (capacity for every frame of `positions`).
    fn empty(
        positions: &[Vec3],
        n_joints: usize,
        samples: &Samples<'_>,
        n_parts: usize,
        mask: Vec<bool>,
        frames_t: Vec<Mat3>,
    ) -> Descriptors {
        let f = positions.len() / n_joints;
        let rows = f * n_joints;
        Descriptors {
            n_frames: f,
            n_joints,
            n_samples: samples.positions.len(),
            n_parts,
            indptr: Vec::with_capacity(rows + 1),
            indices: Vec::new(),
            weights: Vec::new(),
            nearest_distance: Vec::with_capacity(rows),
            nearest_index: Vec::with_capacity(rows),
            part_share: Vec::with_capacity(rows * n_parts),
            part_distance: Vec::with_capacity(rows * n_parts),
            fallback: Vec::with_capacity(rows),
            mask,
            joints: positions.to_vec(),
            samples: samples.positions.to_vec(),
            frames_t,
        }
    }

    /// Concatenate the per-frame outputs, in frame order, into the CSR rows.
    fn append_frames(&mut self, frames: Vec<FrameOut>) {
        let nnz: usize = frames.iter().map(|fo| fo.indices.len()).sum();
        self.indices.reserve(nnz);
        self.weights.reserve(nnz);
        self.indptr.push(0);
        let mut at = 0usize;
        for fo in frames {
            for c in &fo.counts {
                at += c;
                self.indptr.push(at);
            }
            self.indices.extend(fo.indices);
            self.weights.extend(fo.weights);
            self.nearest_distance.extend(fo.nearest_distance);
            self.nearest_index.extend(fo.nearest_index);
            self.part_share.extend(fo.part_share);
            self.part_distance.extend(fo.part_distance);
            self.fallback.extend(fo.fallback);
        }
    }

    /// Number of stored (joint, sample) entries.
    pub fn nnz(&self) -> usize {
        self.indices.len()
    }

    /// Local offsets `r_ij = R_iᵀ (p_j − s_i)` (m) of every entry, in entry order.
    pub fn offsets(&self) -> Vec<Vec3> {
        let mut out = Vec::with_capacity(self.nnz());
        for row in 0..self.n_frames * self.n_joints {
            let p = self.joints[row];
            for e in self.indptr[row]..self.indptr[row + 1] {
                let i = self.indices[e] as usize;
                out.push(self.frames_t[i] * (p - self.samples[i]));
            }
        }
        out
    }

    /// Joint positions `F·J` (m) in the scene whose samples are `target_pos` with frames
    /// `target_frames` (in correspondence with the encoded samples, same count).
    pub fn transfer(&self, target_pos: &[Vec3], target_frames: &[Mat3]) -> Result<Vec<Vec3>> {
        let s = self.n_samples;
        if target_pos.len() != s || target_frames.len() != s {
            return Err(Error::input(format!(
                "transfer: encoded against {s} samples, got {} target positions and {} frames",
                target_pos.len(),
                target_frames.len()
            )));
        }
        // Only the usable samples must be valid: unmatched ones may hold anything.
        let mut rel = vec![Mat3::IDENTITY; s];
        for i in (0..s).filter(|&i| self.mask[i]) {
            if !target_pos[i].is_finite() {
                return Err(Error::input(format!("target_pos: row {i} is not finite")));
            }
            check_frame("target_frames", i, &target_frames[i])?;
            // s'_i + R'_i R_iᵀ (p − s_i): one matrix per sample instead of two per entry.
            rel[i] = target_frames[i] * self.frames_t[i];
        }
        let nj = self.n_joints;
        let mut out = vec![Vec3::ZERO; self.n_frames * nj];
        out.par_chunks_mut(nj).enumerate().for_each(|(f, o)| {
            for (j, oj) in o.iter_mut().enumerate() {
                let row = f * nj + j;
                let p = self.joints[row];
                let (a, b) = (self.indptr[row], self.indptr[row + 1]);
                let mut acc = DVec3::ZERO;
                let mut wsum = 0.0f64;
                for e in a..b {
                    let i = self.indices[e] as usize;
                    let w = self.weights[e] as f64;
                    let q = target_pos[i] + rel[i] * (p - self.samples[i]);
                    acc += w * q.as_dvec3();
                    wsum += w;
                }
                // Weights sum to 1 up to float32 rounding; dividing removes that rounding.
                *oj = (acc / wsum).as_vec3();
            }
        });
        Ok(out)
    }
}

#[cfg(test)]
mod tests;
