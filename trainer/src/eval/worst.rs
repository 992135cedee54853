//! The worst map of each blob against each baseline of at most its bytes per vertex: a
//! mean over maps hides the maps where a method loses (a low sun, most often), and a
//! baseline that stores less and wins anyway (a 62-byte budgeted row against a
//! 64-byte blob) must not escape the comparison.

use super::Row;
use super::method::{Method, MethodRole};

/// One blob against one baseline, over the maps both were shaded under.
#[derive(Debug, Clone, PartialEq)]
pub struct WorstMap {
    /// The blob's label.
    pub method: String,
    /// The baseline's label.
    pub baseline: String,
    /// The largest `RMSE(method) / RMSE(baseline)` over the maps.
    pub ratio: f64,
    /// The map where it is.
    pub map: String,
    /// Maps where the ratio is above 1.
    pub lost: usize,
    /// Maps compared.
    pub maps: usize,
}

/// Every blob of `methods` against every baseline (`MethodRole::Baseline`) whose rows store
/// at most as many bytes per vertex; `rows` name their method by its place in `methods`.
pub fn worst_maps(rows: &[Row], methods: &[Box<dyn Method>]) -> Vec<WorstMap> {
    let of_role = |role: MethodRole| methods.iter().enumerate().filter(move |(_, m)| m.role() == role);
    let mut out = Vec::new();
    for (blob_index, blob) in of_role(MethodRole::Blob) {
        let name = blob.label();
        for (base_index, base) in of_role(MethodRole::Baseline) {
            let base_name = base.label();
            let mut worst: Option<WorstMap> = None;
            let (mut lost, mut maps) = (0, 0);
            for r in rows.iter().filter(|r| r.method_index == blob_index) {
                let Some(b) = rows.iter().find(|b| b.method_index == base_index && b.env == r.env) else { continue };
                // A blob that does not parse stores NaN bytes: compared with nothing.
                let stores_at_most = b.bytes_per_vertex.partial_cmp(&r.bytes_per_vertex).is_some_and(|o| o.is_le());
                if !stores_at_most || b.rmse <= 0.0 {
                    continue;
                }
                let ratio = r.rmse / b.rmse;
                maps += 1;
                lost += usize::from(ratio > 1.0);
                if worst.as_ref().is_none_or(|w| ratio > w.ratio) {
                    worst = Some(WorstMap {
                        method: name.clone(),
                        baseline: base_name.clone(),
                        ratio,
                        map: r.env.clone(),
                        lost: 0,
                        maps: 0,
                    });
                }
            }
            if let Some(w) = worst {
                out.push(WorstMap { lost, maps, ..w });
            }
        }
    }
    out
}

/// The Markdown section of [`worst_maps`], empty when there is nothing to compare.
pub fn markdown(worst: &[WorstMap]) -> String {
    if worst.is_empty() {
        return String::new();
    }
    let mut s = String::from(
        "\n## Worst map against each baseline of at most its bytes\n\n\
         RMSE of the blob over RMSE of the baseline, on the map where it is largest; above 1.00 the baseline wins there.\n\n\
         | method | baseline | worst ratio | on | maps lost |\n|---|---|---|---|---|\n",
    );
    for w in worst {
        s.push_str(&format!(
            "| {} | {} | {:.2} | {} | {} of {} |\n",
            w.method, w.baseline, w.ratio, w.map, w.lost, w.maps
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::environment::Environment;
    use crate::eval::method::MethodStorage;

    /// A method of a role and a name, shading nothing.
    struct Named(&'static str, MethodRole);

    impl Method for Named {
        fn label(&self) -> String {
            self.0.into()
        }
        fn slug(&self) -> String {
            self.0.into()
        }
        fn storage(&self) -> MethodStorage {
            MethodStorage { bytes_per_vertex: 0.0, stored_as: String::new(), shared_bytes: 0 }
        }
        fn role(&self) -> MethodRole {
            self.1
        }
        fn radiance(&self, _: &Environment, _: usize, _: [f32; 3]) -> anyhow::Result<(Vec<[f32; 3]>, f64)> {
            Ok((Vec::new(), 0.0))
        }
    }

    fn row(env: &str, method_index: usize, bytes: f64, rmse: f64) -> Row {
        Row {
            env: env.into(),
            method_index,
            method: String::new(),
            bytes_per_vertex: bytes,
            storage: String::new(),
            shared_bytes: 0,
            rmse,
            psnr: 0.0,
            relative_rmse: 0.0,
            ns_per_vertex: 0.0,
        }
    }

    #[test]
    fn the_worst_map_is_found_and_larger_baselines_are_left_out() {
        // Two methods share a label: rows are joined by place, not by name.
        let methods: Vec<Box<dyn Method>> = vec![
            Box::new(Named("SH order 4 (16 coeff.)", MethodRole::Baseline)),
            Box::new(Named("SH order 2 (4 coeff.)", MethodRole::Baseline)),
            Box::new(Named("PCA k = 128", MethodRole::Baseline)),
            Box::new(Named("nbf", MethodRole::Blob)),
            Box::new(Named("nbf", MethodRole::Reference)),
        ];
        let mut rows = Vec::new();
        for (env, blob, base) in [("a", 1.0, 2.0), ("b", 2.0, 1.0), ("c", 3.0, 3.0)] {
            rows.push(row(env, 0, 64.0, base));
            rows.push(row(env, 1, 16.0, 0.1));
            rows.push(row(env, 2, 128.0, 0.1));
            rows.push(row(env, 3, 64.0, blob));
            rows.push(row(env, 4, 64.0, 100.0));
        }
        let worst = worst_maps(&rows, &methods);
        // The 16-byte row is compared (it stores less), the 128-byte one is not.
        assert_eq!(worst.len(), 2, "{worst:?}");
        let w = &worst[0];
        assert_eq!((w.baseline.as_str(), w.map.as_str(), w.lost, w.maps), ("SH order 4 (16 coeff.)", "b", 1, 3));
        assert!((w.ratio - 2.0).abs() < 1e-12);
        let smaller = &worst[1];
        assert_eq!((smaller.baseline.as_str(), smaller.map.as_str(), smaller.lost), ("SH order 2 (4 coeff.)", "c", 3));
        assert!((smaller.ratio - 30.0).abs() < 1e-9);
        let table = markdown(&worst);
        assert!(table.contains("| nbf | SH order 4 (16 coeff.) | 2.00 | b | 1 of 3 |"), "{table}");
        assert!(!table.contains("PCA k = 128"), "{table}");
    }
}
