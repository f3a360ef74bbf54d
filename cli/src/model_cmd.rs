//! `bodyreshape model build|report`.

use bodyreshape_core::model::{assets::AssetDir, build, report, BodyModel};
use clap::Subcommand;
use std::path::PathBuf;

/// The model committed in `resources/`, embedded so the command works without `../shared`.
static EMBEDDED_MODEL: &[u8] = include_bytes!("../../resources/body-model.brm");

#[derive(Subcommand)]
pub enum ModelCommand {
    /// Build the body model from the CC0 MakeHuman assets (deterministic for a seed).
    Build {
        /// MakeHuman asset folder (`../shared/makehuman`).
        #[arg(long)]
        assets: PathBuf,
        /// Output model file.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = build::BuildOptions::default().seed)]
        seed: u64,
        /// Training population size.
        #[arg(long, default_value_t = build::BuildOptions::default().subjects)]
        subjects: usize,
        /// Held-out subjects for the reconstruction and attribute errors.
        #[arg(long, default_value_t = build::BuildOptions::default().heldout)]
        heldout: usize,
        /// PCA components.
        #[arg(long, default_value_t = build::BuildOptions::default().components)]
        components: usize,
    },
    /// Print what the model is and how well it does, as JSON.
    Report {
        /// Model file (default: the embedded model).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Print one JSON object (the only format; kept for scripts).
        #[arg(long)]
        json: bool,
        /// Also write a picture: front and side silhouettes of the mean and of ±2σ edits.
        #[arg(long)]
        png: Option<PathBuf>,
        /// Sampled bodies the edit checks run on, besides the mean body.
        #[arg(long, default_value_t = 4)]
        bodies: usize,
    },
}

pub fn load(model: Option<&PathBuf>) -> Result<BodyModel, String> {
    match model {
        Some(p) => BodyModel::load(p),
        None => BodyModel::from_bytes(EMBEDDED_MODEL),
    }
    .map_err(|e| e.to_string())
}

pub fn run(cmd: ModelCommand) -> Result<(), String> {
    match cmd {
        ModelCommand::Build {
            assets,
            out,
            seed,
            subjects,
            heldout,
            components,
        } => {
            let dir = AssetDir::open(&assets).map_err(|e| e.to_string())?;
            let opts = build::BuildOptions {
                seed,
                subjects,
                heldout,
                components,
            };
            let t = std::time::Instant::now();
            let model = build::build(&dir, &opts, &|s| eprintln!("model build: {s}"))
                .map_err(|e| e.to_string())?;
            model.save(&out).map_err(|e| e.to_string())?;
            eprintln!(
                "model build: wrote {} ({} components, {:.2}% variance, {:.2} mm held-out RMSE) in {:.1} s",
                out.display(),
                model.shape_count(),
                100.0 * model.build.variance_explained,
                model.build.heldout_vertex_rmse_mm,
                t.elapsed().as_secs_f64()
            );
            Ok(())
        }
        ModelCommand::Report {
            model,
            json: _,
            png,
            bodies,
        } => {
            let model = load(model.as_ref())?;
            let r = report::report(&model, bodies);
            if let Some(p) = png {
                crate::picture::write_edit_sheet(&model, &p)?;
            }
            println!(
                "{}",
                serde_json::to_string_pretty(&r).map_err(|e| e.to_string())?
            );
            Ok(())
        }
    }
}
