//! The fitting mesh: the skin decimated for the tracker's silhouettes. The tracker renders the
//! model hundreds of times a frame, and at video resolution a skin triangle covers about two
//! pixels, so the triangles cost more than the pixels. Quadric-error half-edge collapses
//! (Garland & Heckbert 1997, collapsing each edge onto one of its ends) keep a subset of the
//! skin's own vertices, so a surface point of the fitting mesh is a blend of skinned model
//! vertices and follows every shape and pose exactly as they do.
//!
//! A collapse must keep the surface a manifold with its winding (the link condition, no
//! flipped or degenerate faces, no vertex of valence under 3), leaves any rim of the skin as it
//! is, and is limited in edge length, so that the silhouette stays within a fraction of a
//! pixel of the full mesh's everywhere. Its cost adds the change of skinning weights across
//! the edge, so the bends at the joints keep their detail.

use super::Skin;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Fraction of the skin's triangles the fitting mesh keeps. At a half its silhouette is the
/// skin's within hundredths of a pixel; a quarter was 0.10 px off, enough to sway the
/// tracker's swap and repair decisions.
pub const KEEP: f64 = 0.5;
/// Longest edge a collapse may create, in mean skin edge lengths.
const MAX_EDGE: f64 = 3.5;
/// Weight of the skinning change (summed |Δw|, times the squared edge length) against the
/// quadric error (squared distances to the faces' planes).
const SKIN_WEIGHT: f64 = 1.0;
/// Least cosine between a face's normal before and after a collapse.
const MIN_COS: f64 = 0.3;

/// A subset of the skin's triangles over a subset of its vertices.
#[derive(Clone, Debug)]
pub struct FitMesh {
    /// The skin vertices it uses, ascending.
    pub vertices: Vec<u32>,
    /// Its triangles over `vertices` (local indices), wound as the skin's.
    pub triangles: Vec<[u32; 3]>,
    /// Its triangles over the skin's vertex numbering.
    pub corners: Vec<[u32; 3]>,
}

impl FitMesh {
    /// Decimate a skin to about [`KEEP`] of its triangles, at its rest positions.
    pub fn new(positions: &[[f32; 3]], triangles: &[[u32; 3]], skin: &Skin) -> FitMesh {
        let target = (triangles.len() as f64 * KEEP).round() as usize;
        let kept = Collapser::new(positions, triangles, skin).run(target);
        let mut index = vec![u32::MAX; positions.len()];
        let mut vertices: Vec<u32> = kept.iter().flatten().copied().collect();
        vertices.sort_unstable();
        vertices.dedup();
        for (l, &v) in vertices.iter().enumerate() {
            index[v as usize] = l as u32;
        }
        FitMesh {
            triangles: kept.iter().map(|t| t.map(|v| index[v as usize])).collect(),
            corners: kept,
            vertices,
        }
    }
}

/// A symmetric 4 × 4 quadric, upper triangle row by row: Q(p) = [p 1] K [p 1]ᵀ.
#[derive(Clone, Copy, Default)]
struct Quadric([f64; 10]);

impl Quadric {
    /// The squared distance to the plane n·p + d = 0 (n a unit normal).
    fn plane(n: [f64; 3], d: f64) -> Quadric {
        let e = [n[0], n[1], n[2], d];
        let mut q = [0.0; 10];
        let mut k = 0;
        for i in 0..4 {
            for j in i..4 {
                q[k] = e[i] * e[j];
                k += 1;
            }
        }
        Quadric(q)
    }

    fn add(&mut self, o: &Quadric) {
        self.0.iter_mut().zip(o.0).for_each(|(a, b)| *a += b);
    }

    fn at(&self, p: [f64; 3]) -> f64 {
        let e = [p[0], p[1], p[2], 1.0];
        let mut s = 0.0;
        let mut k = 0;
        for i in 0..4 {
            for j in i..4 {
                let f = if i == j { 1.0 } else { 2.0 };
                s += f * self.0[k] * e[i] * e[j];
                k += 1;
            }
        }
        s
    }
}

/// The best collapse of one vertex, ordered cheapest first (ties: lower vertex).
struct Candidate {
    cost: f64,
    from: u32,
    to: u32,
    stamp: u32,
}

impl PartialEq for Candidate {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

impl Ord for Candidate {
    /// Reversed, for a max-heap that pops the cheapest.
    fn cmp(&self, o: &Self) -> Ordering {
        o.cost
            .total_cmp(&self.cost)
            .then(o.from.cmp(&self.from))
            .then(o.to.cmp(&self.to))
    }
}

struct Collapser<'a> {
    p: Vec<[f64; 3]>,
    skin: &'a Skin,
    faces: Vec<[u32; 3]>,
    alive: Vec<bool>,
    /// Per vertex: its live faces.
    around: Vec<Vec<u32>>,
    quadric: Vec<Quadric>,
    /// Vertices on a rim (or a non-manifold edge), never moved, and those collapsed away.
    locked: Vec<bool>,
    /// Bumped whenever a vertex's candidate is recomputed; older heap entries are stale.
    stamp: Vec<u32>,
    max_edge_sq: f64,
    live: usize,
}

impl<'a> Collapser<'a> {
    fn new(positions: &[[f32; 3]], triangles: &[[u32; 3]], skin: &'a Skin) -> Self {
        let n = positions.len();
        let p: Vec<[f64; 3]> = positions.iter().map(|v| v.map(|c| c as f64)).collect();
        let mut around = vec![Vec::new(); n];
        let mut quadric = vec![Quadric::default(); n];
        let mut edges = std::collections::HashMap::new();
        let mut length = 0.0;
        for (f, t) in triangles.iter().enumerate() {
            if let Some((nrm, _)) = normal(&p, *t) {
                let d = -dot(nrm, p[t[0] as usize]);
                let q = Quadric::plane(nrm, d);
                t.iter().for_each(|&v| quadric[v as usize].add(&q));
            }
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                around[a as usize].push(f as u32);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
                length += dist_sq(p[a as usize], p[b as usize]).sqrt();
            }
        }
        let mut locked = vec![false; n];
        for (&(a, b), &count) in &edges {
            if count != 2 {
                locked[a as usize] = true;
                locked[b as usize] = true;
            }
        }
        let mean_edge = length / (3 * triangles.len()).max(1) as f64;
        Collapser {
            p,
            skin,
            faces: triangles.to_vec(),
            alive: vec![true; triangles.len()],
            around,
            quadric,
            locked,
            stamp: vec![0; n],
            max_edge_sq: (MAX_EDGE * mean_edge).powi(2),
            live: triangles.len(),
        }
    }

    /// Collapse the cheapest valid edges until at most `target` faces are left (or none can
    /// go); the live faces.
    fn run(mut self, target: usize) -> Vec<[u32; 3]> {
        let mut heap = BinaryHeap::new();
        for v in 0..self.p.len() as u32 {
            self.push(&mut heap, v);
        }
        while self.live > target {
            let Some(c) = heap.pop() else { break };
            if c.stamp != self.stamp[c.from as usize] {
                continue;
            }
            // Valid when computed, but a neighbour's collapse may have changed that.
            let ring = self.ring(c.from);
            if !self.valid(c.from, c.to, &ring, &mut Vec::new()) {
                self.push(&mut heap, c.from);
                continue;
            }
            self.collapse(c.from, c.to);
            let mut touched = self.ring(c.to);
            touched.push(c.to);
            for v in touched {
                self.push(&mut heap, v);
            }
        }
        self.faces
            .iter()
            .zip(&self.alive)
            .filter_map(|(f, &a)| a.then_some(*f))
            .collect()
    }

    /// Queue vertex v's cheapest valid collapse (if any), making its older entries stale.
    fn push(&mut self, heap: &mut BinaryHeap<Candidate>, v: u32) {
        self.stamp[v as usize] += 1;
        if self.locked[v as usize] {
            return;
        }
        let ring = self.ring(v);
        let mut costs: Vec<(f64, u32)> = ring.iter().map(|&to| (self.cost(v, to), to)).collect();
        costs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut scratch = Vec::new();
        let best = costs
            .into_iter()
            .find(|&(_, to)| self.valid(v, to, &ring, &mut scratch));
        if let Some((cost, to)) = best {
            heap.push(Candidate {
                cost,
                from: v,
                to,
                stamp: self.stamp[v as usize],
            });
        }
    }

    /// The vertices sharing a live face with v, ascending.
    fn ring(&self, v: u32) -> Vec<u32> {
        let mut r = Vec::new();
        self.ring_into(v, &mut r);
        r
    }

    fn ring_into(&self, v: u32, r: &mut Vec<u32>) {
        r.clear();
        r.extend(
            self.around[v as usize]
                .iter()
                .flat_map(|&f| self.faces[f as usize])
                .filter(|&u| u != v),
        );
        r.sort_unstable();
        r.dedup();
    }

    /// The cost of moving vertex `a` onto its neighbour `b`: the quadric error at b plus the
    /// skinning change.
    fn cost(&self, a: u32, b: u32) -> f64 {
        let (ai, bi) = (a as usize, b as usize);
        let mut q = self.quadric[ai];
        q.add(&self.quadric[bi]);
        let skin = weight_change(self.skin, ai, bi) * dist_sq(self.p[ai], self.p[bi]);
        q.at(self.p[bi]).max(0.0) + SKIN_WEIGHT * skin
    }

    /// Whether moving vertex `a` (whose ring is `ra`) onto its neighbour `b` keeps the mesh
    /// sound.
    fn valid(&self, a: u32, b: u32, ra: &[u32], rb: &mut Vec<u32>) -> bool {
        let (ai, bi) = (a as usize, b as usize);
        if self.locked[ai] {
            return false;
        }
        // Link condition: a and b share exactly the two vertices opposite their edge.
        self.ring_into(b, rb);
        let mut opposite = self.around[ai]
            .iter()
            .map(|&f| self.faces[f as usize])
            .filter(|t| t.contains(&b))
            .map(|t| {
                t.into_iter()
                    .find(|&v| v != a && v != b)
                    .expect("a triangle")
            });
        let (Some(o1), Some(o2), None) = (opposite.next(), opposite.next(), opposite.next()) else {
            return false;
        };
        let shared = ra.iter().filter(|v| rb.binary_search(v).is_ok()).count();
        if shared != 2 || rb.binary_search(&o1).is_err() || rb.binary_search(&o2).is_err() {
            return false;
        }
        // The opposite vertices lose an edge (on the closed surface, a vertex has as many
        // edges as faces); b must keep three.
        let valence = |v: u32| self.around[v as usize].len();
        if valence(o1) <= 3 || valence(o2) <= 3 || ra.len() + rb.len() - 4 < 3 {
            return false;
        }
        // The faces that move with a: no flip, no sliver, no long edge.
        for &f in &self.around[ai] {
            let t = self.faces[f as usize];
            if t.contains(&b) {
                continue;
            }
            let moved = t.map(|v| if v == a { b } else { v });
            let (Some((n0, _)), Some((n1, _))) = (normal(&self.p, t), normal(&self.p, moved))
            else {
                return false;
            };
            if dot(n0, n1) < MIN_COS {
                return false;
            }
            if moved
                .iter()
                .any(|&v| v != b && dist_sq(self.p[v as usize], self.p[bi]) > self.max_edge_sq)
            {
                return false;
            }
        }
        true
    }

    /// Move a onto b: the faces on the edge go, a's others take b.
    fn collapse(&mut self, a: u32, b: u32) {
        let (ai, bi) = (a as usize, b as usize);
        let faces = std::mem::take(&mut self.around[ai]);
        for f in faces {
            let t = &mut self.faces[f as usize];
            if t.contains(&b) {
                self.alive[f as usize] = false;
                self.live -= 1;
                for v in *t {
                    if v != a {
                        self.around[v as usize].retain(|&g| g != f);
                    }
                }
            } else {
                t.iter_mut().filter(|v| **v == a).for_each(|v| *v = b);
                self.around[bi].push(f);
            }
        }
        let qa = self.quadric[ai];
        self.quadric[bi].add(&qa);
        self.locked[ai] = true;
    }
}

/// Summed |Δw| between two vertices' skinning weights (0 to 2).
fn weight_change(skin: &Skin, a: usize, b: usize) -> f64 {
    let w = |v: usize, j: u8| -> f64 {
        skin.joints[v]
            .iter()
            .zip(&skin.weights[v])
            .filter(|(&k, _)| k == j)
            .map(|(_, &w)| w as f64)
            .sum()
    };
    let mut joints: Vec<u8> = skin.joints[a]
        .iter()
        .chain(&skin.joints[b])
        .copied()
        .collect();
    joints.sort_unstable();
    joints.dedup();
    joints.iter().map(|&j| (w(a, j) - w(b, j)).abs()).sum()
}

/// A face's unit normal and its area, None when degenerate.
fn normal(p: &[[f64; 3]], t: [u32; 3]) -> Option<([f64; 3], f64)> {
    let [a, b, c] = t.map(|v| p[v as usize]);
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let w = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [
        u[1] * w[2] - u[2] * w[1],
        u[2] * w[0] - u[0] * w[2],
        u[0] * w[1] - u[1] * w[0],
    ];
    let len = dot(n, n).sqrt();
    (len > 1e-12).then(|| (n.map(|c| c / len), 0.5 * len))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn dist_sq(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    dot(d, d)
}

#[cfg(test)]
mod tests {
    use crate::model::committed as model;
    use crate::render;
    use crate::synth::{Scene, SynthOptions};
    use std::collections::HashMap;

    /// Per undirected edge, its directed uses.
    fn edges(triangles: &[[u32; 3]]) -> HashMap<(u32, u32), Vec<(u32, u32)>> {
        let mut e: HashMap<(u32, u32), Vec<(u32, u32)>> = HashMap::new();
        for t in triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                e.entry((a.min(b), a.max(b))).or_default().push((a, b));
            }
        }
        e
    }

    #[test]
    fn the_fitting_mesh_keeps_half_of_the_skin_as_a_closed_surface_with_its_rims() {
        let model = model();
        let mesh = model.fit_mesh();
        let n = model.triangles.len();
        let kept = mesh.corners.len();
        assert!(kept as f64 <= super::KEEP * n as f64 + 2.0, "{kept} of {n}");
        assert!(kept as f64 >= 0.9 * super::KEEP * n as f64, "{kept} of {n}");
        for (t, c) in mesh.triangles.iter().zip(&mesh.corners) {
            assert_eq!(t.map(|l| mesh.vertices[l as usize]), *c);
            assert!(c[0] != c[1] && c[1] != c[2] && c[0] != c[2]);
        }
        // Every edge joins two faces wound oppositely, except on the skin's own rims (if any),
        // which stay.
        let rims = |e: &HashMap<(u32, u32), Vec<(u32, u32)>>| {
            let mut r: Vec<(u32, u32)> = e
                .iter()
                .filter(|(_, uses)| uses.len() == 1)
                .map(|(&k, _)| k)
                .collect();
            r.sort_unstable();
            r
        };
        let coarse = edges(&mesh.corners);
        for uses in coarse.values() {
            assert!(uses.len() <= 2);
            if uses.len() == 2 {
                assert_ne!(uses[0], uses[1], "two faces wound the same way");
            }
        }
        let full = edges(&model.triangles);
        assert_eq!(rims(&coarse), rims(&full));
        // Collapses keep the topology: V − E + F.
        let euler = |v: usize, e: usize, f: usize| v as i64 - e as i64 + f as i64;
        let used = |t: &[[u32; 3]]| {
            let mut v: Vec<u32> = t.iter().flatten().copied().collect();
            v.sort_unstable();
            v.dedup();
            v.len()
        };
        assert_eq!(
            euler(mesh.vertices.len(), coarse.len(), kept),
            euler(used(&model.triangles), full.len(), n)
        );
    }

    #[test]
    fn its_silhouette_is_the_skins_within_hundredths_of_a_pixel() {
        let model = model();
        let mesh = model.fit_mesh();
        let opts = SynthOptions {
            frames: 48,
            width: 720,
            height: 576,
            ..Default::default()
        };
        let scene = Scene::new(model, &opts).unwrap();
        let cam = &scene.cameras[0];
        let rest = model.rest_shape(&scene.shape);
        let (mut xor, mut contour, mut worst) = (0, 0, 0.0f64);
        for t in (0..48).step_by(4) {
            let mut posed = Vec::new();
            model.pose_rest(&scene.pose(t), &rest, &mut posed);
            let uvz = render::project(cam, &posed);
            let full = render::rasterize_view(cam, &uvz, &model.triangles);
            let sub: Vec<[f64; 3]> = mesh.vertices.iter().map(|&v| uvz[v as usize]).collect();
            let coarse = render::rasterize_view(cam, &sub, &mesh.triangles);
            let x = full
                .mask()
                .iter()
                .zip(coarse.mask())
                .filter(|(a, b)| **a != *b)
                .count();
            let c = full.contour().len();
            worst = worst.max(x as f64 / c as f64);
            xor += x;
            contour += c;
        }
        // The pixels that differ, per contour pixel: the mean offset of the outline (px).
        let mean = xor as f64 / contour as f64;
        // Measured: 0.011 px, the worst frame 0.019 px.
        assert!(
            mean < 0.03 && worst < 0.05,
            "mean {mean:.3} px, worst {worst:.3} px"
        );
    }
}
