//! One part's triangle mesh, validated, with the per-face data the queries need.

use std::collections::HashMap;

use glam::Vec3;

use crate::error::{Error, Result};

/// A validated triangle mesh in world space (metres), plus face normals and the angle-weighted
/// pseudonormals (Bærentzen & Aanæs 2005) of every face's vertices and edges, for the sign of
/// the distance.
#[derive(Debug, Clone)]
pub struct TriMesh {
    pub vertices: Vec<Vec3>,
    pub faces: Vec<[u32; 3]>,
    /// Unit face normals (counter-clockwise winding); zero for zero-area faces.
    pub face_normals: Vec<Vec3>,
    /// Per face, pseudonormals of its vertices 0, 1, 2 (not normalised: only signs are used).
    pub vertex_pn: Vec<[Vec3; 3]>,
    /// Per face, pseudonormals of its edges 01, 12, 20.
    pub edge_pn: Vec<[Vec3; 3]>,
    /// Every edge (vertices welded by exact position) has exactly two faces, with opposite
    /// orientation: the mesh bounds a volume and the sign of the distance is inside/outside.
    pub closed: bool,
    /// Per face, of an open mesh: another face has the same three (welded) vertices and a
    /// face normal pointing the other way — back-to-back faces, as many real furniture meshes
    /// model a thin panel. Next to such a face the sign of the distance is whichever twin the
    /// closest-point query meets first, a tie that rounding decides (a 36 µm move of a thigh
    /// sample 6.5 mm from the island counter's double-faced panel flipped it from inside to
    /// outside, and the whole-motion solve into another local minimum), so the collision term
    /// asks the inside test there. All false for a closed mesh.
    /// `manipret.scene.mesh.two_sided_faces` is the NumPy rule.
    pub two_sided: Vec<bool>,
}

impl TriMesh {
    /// Validate and prepare. `name` goes into error messages.
    pub fn new(name: &str, vertices: Vec<Vec3>, faces: Vec<[u32; 3]>) -> Result<Self> {
        let err = |m: String| Error::scene(format!("part {name:?}: field 'mesh': {m}"));
        if vertices.is_empty() || faces.is_empty() {
            return Err(err(format!(
                "empty mesh ({} vertices, {} faces)",
                vertices.len(),
                faces.len()
            )));
        }
        if let Some(i) = vertices.iter().position(|v| !v.is_finite()) {
            return Err(err(format!("vertex {i} is not finite: {:?}", vertices[i])));
        }
        let n = vertices.len() as u32;
        if let Some(f) = faces.iter().position(|f| f.iter().any(|&i| i >= n)) {
            return Err(err(format!(
                "face {f} has an index out of range 0..{n}: {:?}",
                faces[f]
            )));
        }
        let face_normals: Vec<Vec3> = faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| vertices[i as usize]);
                (b - a).cross(c - a).normalize_or_zero()
            })
            .collect();
        if face_normals.iter().all(|n| *n == Vec3::ZERO) {
            return Err(err(format!(
                "degenerate mesh: all {} triangles have zero area",
                faces.len()
            )));
        }

        // Weld by exact position so that UV seams (split vertices) do not look like borders.
        let mut weld: HashMap<[u32; 3], u32> = HashMap::with_capacity(vertices.len());
        let canon: Vec<u32> = vertices
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let key = [v.x, v.y, v.z].map(|c| (c + 0.0).to_bits()); // +0.0 folds -0 into 0
                *weld.entry(key).or_insert(i as u32)
            })
            .collect();

        let mut vsum = vec![Vec3::ZERO; vertices.len()];
        // edge (lo, hi) → (normal sum, faces, orientation balance)
        let mut esum: HashMap<(u32, u32), (Vec3, u32, i32)> =
            HashMap::with_capacity(faces.len() * 2);
        for (f, tri) in faces.iter().enumerate() {
            let nf = face_normals[f];
            let c = tri.map(|i| canon[i as usize]);
            let p = tri.map(|i| vertices[i as usize]);
            for k in 0..3 {
                let (a, b, o) = (p[k], p[(k + 1) % 3], p[(k + 2) % 3]);
                let angle = (b - a).angle_between(o - a);
                if angle.is_finite() {
                    vsum[c[k] as usize] += angle * nf;
                }
                let (u, v) = (c[k], c[(k + 1) % 3]);
                let key = (u.min(v), u.max(v));
                let e = esum.entry(key).or_insert((Vec3::ZERO, 0, 0));
                e.0 += nf;
                e.1 += 1;
                e.2 += if u < v { 1 } else { -1 };
            }
        }
        let closed = esum.values().all(|&(_, count, bal)| count == 2 && bal == 0);
        let two_sided = if closed {
            vec![false; faces.len()]
        } else {
            two_sided_faces(&faces, &canon, &face_normals)
        };
        let mut vertex_pn = Vec::with_capacity(faces.len());
        let mut edge_pn = Vec::with_capacity(faces.len());
        for tri in &faces {
            let c = tri.map(|i| canon[i as usize]);
            vertex_pn.push(c.map(|i| vsum[i as usize]));
            edge_pn.push([0, 1, 2].map(|k| {
                let (u, v) = (c[k], c[(k + 1) % 3]);
                esum[&(u.min(v), u.max(v))].0
            }));
        }
        Ok(TriMesh {
            vertices,
            faces,
            face_normals,
            vertex_pn,
            edge_pn,
            closed,
            two_sided,
        })
    }

    /// The three corners of face `f`.
    #[inline]
    pub fn triangle(&self, f: usize) -> [Vec3; 3] {
        self.faces[f].map(|i| self.vertices[i as usize])
    }
}

/// Per face: whether another face has the same welded vertices (`canon`: every vertex's
/// first vertex at its exact position, -0.0 as 0.0; in any order) and a face normal
/// pointing the other way ([`TriMesh::two_sided`]).
fn two_sided_faces(faces: &[[u32; 3]], canon: &[u32], normals: &[Vec3]) -> Vec<bool> {
    let mut groups: HashMap<[u32; 3], Vec<usize>> = HashMap::new();
    for (i, f) in faces.iter().enumerate() {
        let mut key = f.map(|v| canon[v as usize]);
        key.sort_unstable();
        groups.entry(key).or_default().push(i);
    }
    let mut out = vec![false; faces.len()];
    for idx in groups.values().filter(|g| g.len() > 1) {
        for &a in idx {
            out[a] = idx.iter().any(|&b| normals[a].dot(normals[b]) < 0.0);
        }
    }
    out
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A unit cube [0, 1]³ with outward normals, 12 triangles.
    pub fn cube() -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let v: Vec<Vec3> = (0..8)
            .map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32))
            .collect();
        let quads = [
            [0, 2, 3, 1], // z = 0, normal -z
            [4, 5, 7, 6], // z = 1, +z
            [0, 1, 5, 4], // y = 0, -y
            [2, 6, 7, 3], // y = 1, +y
            [0, 4, 6, 2], // x = 0, -x
            [1, 3, 7, 5], // x = 1, +x
        ];
        let f = quads
            .iter()
            .flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        (v, f)
    }

    #[test]
    fn cube_is_closed_and_outward() {
        let (v, f) = cube();
        let m = TriMesh::new("cube", v, f).unwrap();
        assert!(m.closed);
        for (i, n) in m.face_normals.iter().enumerate() {
            let [a, b, c] = m.triangle(i);
            let centre = (a + b + c) / 3.0 - Vec3::splat(0.5);
            assert!(n.dot(centre) > 0.0, "face {i} points inward");
        }
    }

    #[test]
    fn rejects_bad_meshes() {
        let (v, f) = cube();
        let mut nan = v.clone();
        nan[3].y = f32::NAN;
        let e = TriMesh::new("box", nan, f.clone()).unwrap_err();
        assert!(matches!(&e, Error::Scene(m) if m.contains("\"box\"") && m.contains("not finite")));
        assert!(TriMesh::new("box", v.clone(), vec![]).is_err());
        assert!(TriMesh::new("box", v.clone(), vec![[0, 1, 8]]).is_err());
        let e = TriMesh::new("flat", v, vec![[0, 1, 1], [2, 2, 2]]).unwrap_err();
        assert!(e.to_string().contains("zero area"));
    }

    #[test]
    fn open_mesh_is_not_closed() {
        let (v, mut f) = cube();
        f.pop();
        assert!(!TriMesh::new("open", v, f).unwrap().closed);
    }

    #[test]
    fn two_sided_faces_are_reversed_twins_of_welded_vertices() {
        // Faces: 0 and its reversed twin 1 (one corner at -0.0: welded to 0.0), 2 and a
        // duplicate of the same orientation 3, a single face 4.
        let v = vec![
            Vec3::ZERO,
            Vec3::X,
            Vec3::Y,
            Vec3::Z,
            Vec3::new(-0.0, 0.0, 0.0),
        ];
        let f = vec![[0, 1, 2], [4, 2, 1], [0, 1, 3], [1, 3, 0], [1, 2, 3]];
        let m = TriMesh::new("panel", v, f).unwrap();
        assert!(!m.closed);
        assert_eq!(m.two_sided, vec![true, true, false, false, false]);
    }
}
