//! `nbf sky`: analytic clear skies with a sun, one map or a time-of-day sweep.

use std::path::PathBuf;

use super::{Low, float_in};
use crate::io::progress::count;
use crate::light::sky::{Sweep, write_sweep, write_sweep_set};

#[derive(clap::Args)]
pub(super) struct Args {
    /// Sun elevation above the horizon, degrees, 0 to 90; a comma list sweeps
    /// (`--elevations 2,5,10,20,40,70`).
    #[arg(long = "elevation", visible_alias = "elevations", value_delimiter = ',', default_value = "30",
          allow_negative_numbers = true, value_parser = |s: &str| float_in(s, 0.0, 90.0, Low::Closed))]
    elevations: Vec<f32>,
    /// Sun azimuth, degrees from +X towards +Z, -360 to 360; a comma list sweeps.
    #[arg(long = "azimuth", visible_alias = "azimuths", value_delimiter = ',', default_value = "0",
          allow_negative_numbers = true, value_parser = |s: &str| float_in(s, -360.0, 360.0, Low::Closed))]
    azimuths: Vec<f32>,
    /// Atmospheric turbidity, 1.7 (very clear) to 10 (hazy); a comma list sweeps.
    #[arg(long, value_delimiter = ',', default_value = "3", allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, 1.7, 10.0, Low::Closed))]
    turbidity: Vec<f32>,
    /// Albedo of the ground below the horizon, 0 to 1.
    #[arg(long, default_value_t = 0.2, allow_negative_numbers = true,
          value_parser = |s: &str| float_in(s, 0.0, 1.0, Low::Closed))]
    ground_albedo: f32,
    /// Width of each map in pixels (height is half), even, 2 to 16384.
    #[arg(long, default_value_t = 1024, value_parser = even_width)]
    width: u32,
    /// Octahedral side N of an environment set (`--out` ending in .envs), 1 to 256.
    #[arg(long, visible_alias = "resolution", default_value_t = 32, value_parser = clap::value_parser!(u32).range(1..=256))]
    res: u32,
    /// An .hdr file for one sky; a folder for a sweep (files
    /// `sky-e<elevation>-a<azimuth>-t<turbidity>.hdr`); or an .envs file: the skies
    /// evaluated straight into an environment set of side --res, for `nbf train`.
    #[arg(long)]
    out: PathBuf,
}

pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let Args { elevations, azimuths, turbidity, ground_albedo, width, res, out } = args;
    let sweep = Sweep { elevations, azimuths, turbidities: turbidity, ground_albedo };
    let written = if out.extension().is_some_and(|e| e.eq_ignore_ascii_case("envs")) {
        write_sweep_set(&sweep, res, &out)?.maps.len()
    } else {
        write_sweep(&sweep, width, &out)?.len()
    };
    eprintln!("wrote {} to {}", count(written, "sky", "skies"), out.display());
    Ok(())
}

fn even_width(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u32>() {
        Ok(w) if (2..=16384).contains(&w) && w.is_multiple_of(2) => Ok(w),
        _ => Err("must be an even number of pixels, 2 to 16384".to_string()),
    }
}
