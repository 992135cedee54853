//! What `nbf eval` reports: the markdown table of its rows, means first, then every
//! environment, and each blob's worst map.

use std::fmt::Write as _;

use super::Row;
use super::method::Method;
use super::worst;
use crate::scene::bake::Bake;

/// The table: mean over environments per method, then every environment.
pub fn markdown(rows: &[Row], methods: &[Box<dyn Method>], scene: &Bake) -> String {
    let mut s = String::new();
    let info = scene.info();
    let _ = writeln!(
        s,
        "Scene: {} ({} vertices, N = {}). RMSE and PSNR: 8-bit sRGB over the pixels that see the scene \
         (background excluded); relative RMSE: per-vertex linear radiance; time: one thread, per vertex, \
         three channels, the light's projection excluded.\n",
        info.source, info.total_vertices, info.settings.resolution
    );
    let header = "| method | bytes/vertex | stored as | shared (KB) | RMSE (8-bit) | PSNR (dB) | relative RMSE | ns/vertex |\n|---|---|---|---|---|---|---|---|\n";
    let _ = write!(s, "## Mean over environments\n\n{header}");
    for index in 0..methods.len() {
        let of: Vec<&Row> = rows.iter().filter(|r| r.method_index == index).collect();
        let mean = |f: fn(&Row) -> f64| of.iter().map(|r| f(r)).sum::<f64>() / of.len().max(1) as f64;
        if let Some(first) = of.first() {
            let figures = [mean(|r| r.rmse), mean(|r| r.psnr), mean(|r| r.relative_rmse), mean(|r| r.ns_per_vertex)];
            table_row(&mut s, first, figures);
        }
    }
    s.push_str(&worst::markdown(&worst::worst_maps(rows, methods)));
    let mut envs: Vec<&str> = rows.iter().map(|r| r.env.as_str()).collect();
    envs.dedup();
    for env in envs {
        let _ = write!(
            s,
            "\n## {env}\n\nSheet: `{env}/sheet.png` (rows: reference, then the methods in this order, each under its name and RMSE; columns: image, error x5).\n\n{header}"
        );
        for r in rows.iter().filter(|r| r.env == env) {
            table_row(&mut s, r, [r.rmse, r.psnr, r.relative_rmse, r.ns_per_vertex]);
        }
    }
    s
}

/// One line of the tables: the method of `row` and `figures` (RMSE, PSNR, relative
/// RMSE, ns per vertex: one map's, or their means).
fn table_row(s: &mut String, row: &Row, figures: [f64; 4]) {
    let [rmse, psnr, relative_rmse, ns] = figures;
    let _ = writeln!(
        s,
        "| {} | {} | {} | {} | {rmse:.2} | {psnr:.2} | {relative_rmse:.4} | {ns:.0} |",
        row.method,
        row.bytes_per_vertex,
        row.storage,
        row.shared_bytes.div_ceil(1024),
    );
}
