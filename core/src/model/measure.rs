//! Tape-measure attributes of a rest-pose body (paper §5.1, Q = 7 semantic attributes):
//! height, weight (closed-mesh volume × body density), breast / waist / hip girth (perimeter of
//! the convex hull of the torso's horizontal cross-section at a landmark height, as a tape pulled
//! round the body reads) and leg length (crotch height). Muscularity has no tape measure: the
//! model estimates it linearly from the shape coefficients (see `attributes`).

use serde::{Deserialize, Serialize};

pub const ATTRIBUTE_COUNT: usize = 7;

/// Body density used to turn volume into weight (kg/m³).
pub const BODY_DENSITY: f64 = 1010.0;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Attribute {
    Height,
    Weight,
    BreastGirth,
    WaistGirth,
    HipGirth,
    LegLength,
    Muscularity,
}

impl Attribute {
    pub const ALL: [Attribute; ATTRIBUTE_COUNT] = [
        Attribute::Height,
        Attribute::Weight,
        Attribute::BreastGirth,
        Attribute::WaistGirth,
        Attribute::HipGirth,
        Attribute::LegLength,
        Attribute::Muscularity,
    ];
    pub fn index(self) -> usize {
        self as usize
    }
    pub fn name(self) -> &'static str {
        match self {
            Attribute::Height => "height",
            Attribute::Weight => "weight",
            Attribute::BreastGirth => "breast_girth",
            Attribute::WaistGirth => "waist_girth",
            Attribute::HipGirth => "hip_girth",
            Attribute::LegLength => "leg_length",
            Attribute::Muscularity => "muscularity",
        }
    }
    pub fn unit(self) -> &'static str {
        match self {
            Attribute::Weight => "kg",
            Attribute::Muscularity => "%",
            _ => "cm",
        }
    }
    pub fn from_name(s: &str) -> Option<Attribute> {
        Attribute::ALL.into_iter().find(|a| a.name() == s)
    }
}

/// Where on the mesh to measure: fixed vertices whose heights give the girth planes and the
/// crotch, the triangles of the torso and legs (arms excluded, so a hanging arm never enters a
/// girth), and boundary loops to cap before taking the volume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Landmarks {
    pub bust_vertex: u32,
    pub waist_vertex: u32,
    pub hip_vertex: u32,
    pub crotch_vertex: u32,
    pub torso_triangles: Vec<u32>,
    pub hole_loops: Vec<Vec<u32>>,
}

/// Lowest and highest y of a mesh (metres): its height is the difference.
pub fn vertical_extent(vertices: &[[f32; 3]]) -> (f64, f64) {
    vertices.iter().fold((f64::MAX, f64::MIN), |(lo, hi), v| {
        (lo.min(v[1] as f64), hi.max(v[1] as f64))
    })
}

/// The six geometric attributes of a rest-pose mesh in metres; muscularity is left at 0 for the
/// caller (the model) to fill in.
pub fn measure_geometry(
    vertices: &[[f32; 3]],
    triangles: &[[u32; 3]],
    lm: &Landmarks,
) -> [f64; ATTRIBUTE_COUNT] {
    let (lo, hi) = vertical_extent(vertices);
    let y = |i: u32| vertices[i as usize][1] as f64;
    let girth = |h: f64| 100.0 * cross_section_girth(vertices, triangles, &lm.torso_triangles, h);
    [
        100.0 * (hi - lo),
        BODY_DENSITY * closed_volume(vertices, triangles, &lm.hole_loops),
        girth(y(lm.bust_vertex)),
        girth(y(lm.waist_vertex)),
        girth(y(lm.hip_vertex)),
        100.0 * (y(lm.crotch_vertex) - lo),
        0.0,
    ]
}

fn p64(v: [f32; 3]) -> [f64; 3] {
    [v[0] as f64, v[1] as f64, v[2] as f64]
}

/// Enclosed volume by the divergence theorem, Σ v0·(v1×v2)/6, with every hole capped by a fan
/// around its centroid.
pub fn closed_volume(vertices: &[[f32; 3]], triangles: &[[u32; 3]], holes: &[Vec<u32>]) -> f64 {
    let tet = |a: [f64; 3], b: [f64; 3], c: [f64; 3]| {
        (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
            + a[2] * (b[0] * c[1] - b[1] * c[0]))
            / 6.0
    };
    let mut vol: f64 = triangles
        .iter()
        .map(|t| {
            tet(
                p64(vertices[t[0] as usize]),
                p64(vertices[t[1] as usize]),
                p64(vertices[t[2] as usize]),
            )
        })
        .sum();
    for lp in holes {
        let n = lp.len() as f64;
        let mut c = [0.0; 3];
        for &i in lp {
            let v = p64(vertices[i as usize]);
            for k in 0..3 {
                c[k] += v[k] / n;
            }
        }
        for k in 0..lp.len() {
            let a = p64(vertices[lp[k] as usize]);
            let b = p64(vertices[lp[(k + 1) % lp.len()] as usize]);
            vol += tet(c, a, b);
        }
    }
    vol.abs()
}

/// Boundary loops of a triangle mesh, each oriented so that capping it with a centroid fan
/// (c, a, b) is consistent with the mesh orientation.
pub fn boundary_loops(triangles: &[[u32; 3]]) -> Vec<Vec<u32>> {
    use std::collections::BTreeMap;
    let mut directed: BTreeMap<(u32, u32), i32> = BTreeMap::new();
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *directed.entry((a, b)).or_default() += 1;
        }
    }
    // A boundary edge a→b has no twin b→a; the cap runs the other way round: b→a.
    let mut next: BTreeMap<u32, u32> = directed
        .keys()
        .filter(|(a, b)| !directed.contains_key(&(*b, *a)))
        .map(|&(a, b)| (b, a))
        .collect();
    let mut loops = Vec::new();
    while let Some((&start, _)) = next.iter().next() {
        let mut lp = vec![start];
        let mut cur = next.remove(&start).expect("present");
        while cur != start {
            lp.push(cur);
            match next.remove(&cur) {
                Some(n) => cur = n,
                None => break,
            }
        }
        loops.push(lp);
    }
    loops
}

/// Perimeter of the convex hull of the plane y = h cut through the given triangles (metres).
pub fn cross_section_girth(
    vertices: &[[f32; 3]],
    triangles: &[[u32; 3]],
    subset: &[u32],
    h: f64,
) -> f64 {
    let mut pts: Vec<[f64; 2]> = Vec::new();
    for &ti in subset {
        let t = triangles[ti as usize];
        let p = t.map(|i| p64(vertices[i as usize]));
        for k in 0..3 {
            let (a, b) = (p[k], p[(k + 1) % 3]);
            let (da, db) = (a[1] - h, b[1] - h);
            if (da < 0.0) != (db < 0.0) {
                let s = da / (da - db);
                pts.push([a[0] + s * (b[0] - a[0]), a[2] + s * (b[2] - a[2])]);
            }
        }
    }
    let hull = convex_hull(pts);
    let n = hull.len();
    if n < 2 {
        return 0.0;
    }
    (0..n)
        .map(|k| {
            let (a, b) = (hull[k], hull[(k + 1) % n]);
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
        })
        .sum()
}

/// Andrew's monotone chain; counter-clockwise hull without collinear points.
pub fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
        let v = (0..8)
            .map(|i| [(i & 1) as f32, ((i >> 1) & 1) as f32, ((i >> 2) & 1) as f32])
            .collect();
        let quads = [
            [0, 2, 3, 1],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 6, 7, 3],
            [0, 4, 6, 2],
            [1, 3, 7, 5],
        ];
        let t = quads
            .iter()
            .flat_map(|q: &[u32; 4]| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
            .collect();
        (v, t)
    }

    #[test]
    fn cube_volume_and_girth() {
        let (v, t) = cube();
        assert!((closed_volume(&v, &t, &[]) - 1.0).abs() < 1e-9);
        let all: Vec<u32> = (0..t.len() as u32).collect();
        assert!((cross_section_girth(&v, &t, &all, 0.5) - 4.0).abs() < 1e-9);
        assert!(boundary_loops(&t).is_empty());
    }

    #[test]
    fn open_mesh_is_capped_before_the_volume() {
        let (v, mut t) = cube();
        t.truncate(10); // drop the last face (two triangles): a square hole
        let loops = boundary_loops(&t);
        assert_eq!(loops.len(), 1);
        assert_eq!(loops[0].len(), 4);
        assert!((closed_volume(&v, &t, &loops) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn hull_of_a_circle_has_its_perimeter() {
        let pts: Vec<[f64; 2]> = (0..720)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 720.0;
                [a.cos(), a.sin()]
            })
            .chain([[0.1, 0.2], [-0.3, 0.0]])
            .collect();
        let hull = convex_hull(pts);
        assert_eq!(hull.len(), 720);
    }
}
