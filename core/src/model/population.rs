//! The synthetic adult population the shape space is learned from (paper §4.1 learns it from
//! scans; we sample MakeHuman instead). Each subject draws the macro modifiers (gender, age,
//! muscle, weight, height, proportions, race, breast size/firmness) within realistic adult ranges
//! and every local modifier (waist, hips, bust, limb lengths and girths, stomach, buttocks, neck
//! ...) independently, then the mesh is the base plus the weighted targets, as MakeHuman does.

use super::assets::{AssetDir, Target};
use super::ModelError;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Spread of the local modifiers (each in −1..1) around 0.
pub const LOCAL_SIGMA: f64 = 0.3;
/// Youngest and oldest sampled subject (years).
pub const AGE_YEARS: (f64, f64) = (17.0, 61.0);

/// Macro modifier values, MakeHuman's 0..1 scales (race: three weights summing to one).
#[derive(Clone, Debug)]
pub struct Macro {
    pub gender: f64,
    pub age: f64,
    pub muscle: f64,
    pub weight: f64,
    pub height: f64,
    pub proportions: f64,
    pub race: [f64; 3],
    pub cupsize: f64,
    pub firmness: f64,
}

#[derive(Clone, Debug)]
pub struct Subject {
    pub macros: Macro,
    /// One value in −1..1 per local modifier, in [`Population::locals`] order.
    pub locals: Vec<f64>,
}

/// A local modifier: targets weighted by −v for v < 0 and by v for v > 0 (both sides at once
/// for left/right pairs, so sampled bodies stay symmetric).
#[derive(Clone, Debug)]
pub struct LocalModifier {
    pub name: String,
    pub negative: Vec<String>,
    pub positive: Vec<String>,
}

/// MakeHuman age scale: 0.1875 = 11 years, 0.5 = 25, 1 = 90, piecewise linear.
pub fn age_value(years: f64) -> f64 {
    if years < 25.0 {
        0.1875 + (years - 11.0) / 14.0 * 0.3125
    } else {
        0.5 + (years - 25.0) / 65.0 * 0.5
    }
}

/// Piecewise-linear weights of a three-level category (min/average/max) at value v in 0..1.
fn three_level(v: f64, names: [&'static str; 3]) -> Vec<(&'static str, f64)> {
    if v < 0.5 {
        vec![(names[0], (0.5 - v) / 0.5), (names[1], v / 0.5)]
    } else {
        vec![(names[1], (1.0 - v) / 0.5), (names[2], (v - 0.5) / 0.5)]
    }
}

/// A two-sided category whose middle has no target (height, proportions).
fn two_sided(v: f64, low: &'static str, high: &'static str) -> Vec<(&'static str, f64)> {
    if v < 0.5 {
        vec![(low, (0.5 - v) / 0.5)]
    } else {
        vec![(high, (v - 0.5) / 0.5)]
    }
}

impl Macro {
    fn ages(&self) -> Vec<(&'static str, f64)> {
        let a = self.age;
        if a < 0.5 {
            let t = (a - 0.1875) / (0.5 - 0.1875);
            vec![("child", 1.0 - t), ("young", t)]
        } else {
            vec![("young", (1.0 - a) / 0.5), ("old", (a - 0.5) / 0.5)]
        }
    }

    /// Every macro target (path below `targets/`) with its weight: the product of the weights
    /// of its categories (MakeHuman's combination rule).
    pub fn targets(&self) -> Vec<(String, f64)> {
        let genders = [("female", 1.0 - self.gender), ("male", self.gender)];
        let ages = self.ages();
        let muscles = three_level(self.muscle, ["minmuscle", "averagemuscle", "maxmuscle"]);
        let weights = three_level(self.weight, ["minweight", "averageweight", "maxweight"]);
        let cups = three_level(self.cupsize, ["mincup", "averagecup", "maxcup"]);
        let firms = three_level(
            self.firmness,
            ["minfirmness", "averagefirmness", "maxfirmness"],
        );
        let heights = two_sided(self.height, "minheight", "maxheight");
        let props = two_sided(self.proportions, "uncommonproportions", "idealproportions");
        let races = ["african", "asian", "caucasian"];
        let mut out = Vec::new();
        for &(g, wg) in &genders {
            for &(a, wa) in &ages {
                for (r, wr) in races.iter().zip(self.race) {
                    out.push((format!("macrodetails/{r}-{g}-{a}"), wr * wg * wa));
                }
                for &(m, wm) in &muscles {
                    for &(w, ww) in &weights {
                        let base = wg * wa * wm * ww;
                        let gamw = format!("{g}-{a}-{m}-{w}");
                        out.push((format!("macrodetails/universal-{gamw}"), base));
                        for &(h, wh) in &heights {
                            out.push((format!("macrodetails/height/{gamw}-{h}"), base * wh));
                        }
                        for &(p, wp) in &props {
                            out.push((format!("macrodetails/proportions/{gamw}-{p}"), base * wp));
                        }
                        for &(c, wc) in &cups {
                            for &(f, wf) in &firms {
                                out.push((format!("breast/{gamw}-{c}-{f}"), base * wc * wf));
                            }
                        }
                    }
                }
            }
        }
        out.retain(|(_, w)| *w > 1e-9);
        out
    }
}

fn clipped(rng: &mut ChaCha8Rng, mean: f64, sd: f64, lo: f64, hi: f64) -> f64 {
    Normal::new(mean, sd)
        .expect("valid normal")
        .sample(rng)
        .clamp(lo, hi)
}

/// Draw one adult. Gender is bimodal (people are mostly clearly female or male), the other
/// macros are clipped normals around MakeHuman's average, race a random mixture.
pub fn sample_subject(rng: &mut ChaCha8Rng, local_count: usize) -> Subject {
    let male = rng.gen_bool(0.5);
    let g = clipped(rng, 0.0, 0.08, 0.0, 1.0).abs();
    let years = rng.gen_range(AGE_YEARS.0..=AGE_YEARS.1);
    let mut race = [0.0; 3];
    for r in &mut race {
        *r = -(1.0 - rng.gen::<f64>()).ln();
    }
    let sum: f64 = race.iter().sum();
    race.iter_mut().for_each(|r| *r /= sum);
    let macros = Macro {
        gender: if male { 1.0 - g } else { g },
        age: age_value(years),
        muscle: clipped(rng, 0.5, 0.12, 0.15, 0.85),
        weight: clipped(rng, 0.5, 0.13, 0.15, 0.85),
        height: clipped(rng, 0.5, 0.07, 0.25, 0.75),
        proportions: clipped(rng, 0.5, 0.12, 0.2, 0.8),
        race,
        cupsize: clipped(rng, 0.5, 0.12, 0.2, 0.8),
        firmness: clipped(rng, 0.5, 0.12, 0.2, 0.8),
    };
    let locals = (0..local_count)
        .map(|_| clipped(rng, 0.0, LOCAL_SIGMA, -1.0, 1.0))
        .collect();
    Subject { macros, locals }
}

/// The loaded targets and modifier table.
pub struct Population {
    pub locals: Vec<LocalModifier>,
    targets: BTreeMap<String, Target>,
}

/// Local modifier groups sampled, from `targets/target.json`. Pure translations of body parts
/// and knee valgus are left out: they move parts rather than reshape them.
const LOCAL_GROUPS: [&str; 8] = [
    "arms", "breast", "buttocks", "hip", "legs", "neck", "stomach", "torso",
];

fn local_modifiers(assets: &AssetDir) -> Result<Vec<LocalModifier>, ModelError> {
    let table = super::assets::read_json(&assets.path("targets/target.json"))?;
    let mut out = Vec::new();
    for group in LOCAL_GROUPS {
        let cats = table[group]["categories"].as_array().ok_or_else(|| {
            ModelError::Asset(format!("target.json has no categories for `{group}`"))
        })?;
        for cat in cats {
            let name = cat["name"].as_str().unwrap_or_default();
            if name.contains("trans") || name.contains("valgus") {
                continue;
            }
            let o = &cat["opposites"];
            let side = |sign: &str| -> Vec<String> {
                ["left", "right", "unsided"]
                    .iter()
                    .filter_map(|s| o[format!("{sign}-{s}")].as_str())
                    .filter(|t| !t.is_empty())
                    .map(|t| format!("{group}/{t}"))
                    .filter(|t| assets.target_path(t).is_file())
                    .collect()
            };
            let (negative, positive) = (side("negative"), side("positive"));
            if !negative.is_empty() || !positive.is_empty() {
                out.push(LocalModifier {
                    name: format!("{group}/{name}"),
                    negative,
                    positive,
                });
            }
        }
    }
    Ok(out)
}

impl Population {
    /// Load every target an adult subject can use (babies' targets are skipped).
    pub fn load(assets: &AssetDir) -> Result<Self, ModelError> {
        let locals = local_modifiers(assets)?;
        let mut names: Vec<String> = locals
            .iter()
            .flat_map(|m| m.negative.iter().chain(m.positive.iter()).cloned())
            .collect();
        for dir in [
            "macrodetails",
            "macrodetails/height",
            "macrodetails/proportions",
            "breast",
        ] {
            let rd = std::fs::read_dir(assets.path(&format!("targets/{dir}")))
                .map_err(|e| ModelError::Asset(format!("targets/{dir}: {e}")))?;
            for e in rd.flatten() {
                let f = e.file_name().to_string_lossy().to_string();
                if let Some(stem) = f.strip_suffix(".target.gz") {
                    if !stem.contains("baby") {
                        names.push(format!("{dir}/{stem}"));
                    }
                }
            }
        }
        names.sort();
        names.dedup();
        let targets = names
            .par_iter()
            .map(|n| Ok((n.clone(), Target::read(&assets.target_path(n))?)))
            .collect::<Result<BTreeMap<_, _>, ModelError>>()?;
        Ok(Population { locals, targets })
    }

    /// Offsets of a subject from the base mesh, for every base-mesh vertex (base units).
    /// Macro combinations the assets do not have (the neutral breast target) contribute nothing;
    /// a missing universal or race target is an error.
    pub fn offsets(&self, s: &Subject, vertex_count: usize) -> Result<Vec<[f32; 3]>, ModelError> {
        let mut acc = vec![[0f32; 3]; vertex_count];
        for (name, w) in s.macros.targets() {
            match self.targets.get(&name) {
                Some(t) => t.accumulate(w as f32, &mut acc),
                None if name.starts_with("breast/") => {}
                None => return Err(ModelError::Asset(format!("missing target {name}"))),
            }
        }
        for (m, &v) in self.locals.iter().zip(&s.locals) {
            let list = if v < 0.0 { &m.negative } else { &m.positive };
            for name in list {
                self.targets[name].accumulate(v.abs() as f32, &mut acc);
            }
        }
        Ok(acc)
    }

    /// The target a named local modifier's positive side uses (for landmark placement).
    pub fn target(&self, name: &str) -> Option<&Target> {
        self.targets.get(name)
    }
}
