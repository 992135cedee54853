//! Old checkpoints brought up to today's layout before they are read, as JSON.
//!
//! The configuration: checkpoints written before the recipe was a type hold a flat
//! one, in which the model it trained was `neural` present, else
//! `stage1.light_weighted`, else `stage1.principal` (the linear recipe, when with the
//! dot product and linear light input, as every committed one was), else the paper's
//! networks. A principal run outside the linear recipe reads as `networks`, whose
//! float model and export are the same for its networks.
//!
//! The header: checkpoints written before recipes were modules named their solved
//! part by a field per recipe, `codes: [record_len, clusters]` or `neural:
//! directions`; today's name it by one, `solved` (`train::checkpoint::SolvedHeader`). The
//! arrays kept their names.

use anyhow::Context as _;
use serde_json::{Map, Value, json};

/// Today's configuration (as JSON) of a flat one.
pub fn flat_config(old: &Value) -> anyhow::Result<Value> {
    let at = |path: &[&str]| -> anyhow::Result<Value> {
        let mut v = old;
        for key in path {
            v = v.get(*key).with_context(|| format!("the configuration has no {}", path.join(".")))?;
        }
        Ok(v.clone())
    };
    let flag = |path: &[&str]| at(path).map(|v| v.as_bool().unwrap_or(false));
    let sun = || -> anyhow::Result<Value> {
        let p = at(&["light_mix_sun_probability"])?.as_f64().unwrap_or(-1.0);
        Ok(if p >= 0.0 { json!(p) } else { Value::Null })
    };
    let recipe = if let Some(neural) = old.get("neural").filter(|v| !v.is_null()) {
        let mut r = neural.as_object().cloned().context("`neural` is not a table")?;
        r.insert("kind".into(), json!("neural"));
        r.insert("mode".into(), at(&["mode"])?);
        r.insert("latent_dim".into(), at(&["latent_dim"])?);
        r.insert("light_ridge".into(), at(&["stage1", "light_ridge"])?);
        Value::Object(r)
    } else if flag(&["stage1", "light_weighted"])? {
        let mut r = at(&["codes"])?.as_object().cloned().context("`codes` is not a table")?;
        r.insert("kind".into(), json!("coded"));
        r.insert("directions".into(), at(&["latent_dim"])?);
        r.insert("light_ridge".into(), at(&["stage1", "light_ridge"])?);
        Value::Object(r)
    } else if flag(&["stage1", "principal"])?
        && flag(&["dpi", "dot_product"])?
        && at(&["light_input"])? == json!("linear")
    {
        json!({
            "kind": "linear",
            "mode": at(&["mode"])?,
            "latent_dim": at(&["latent_dim"])?,
            "sun_probability": sun()?,
            "dpi": { "hidden": at(&["dpi", "hidden"])?, "activation": at(&["dpi", "activation"])? },
            "dpi_training": at(&["stage2"])?,
        })
    } else {
        let mut training: Map<String, Value> =
            at(&["stage1"])?.as_object().cloned().context("`stage1` is not a table")?;
        for key in ["principal", "light_weighted", "light_ridge"] {
            training.remove(key);
        }
        json!({
            "kind": "networks",
            "mode": at(&["mode"])?,
            "latent_dim": at(&["latent_dim"])?,
            "light_input": at(&["light_input"])?,
            "sun_probability": sun()?,
            "encoder": at(&["encoder"])?,
            "encoder_training": training,
            "dpi": at(&["dpi"])?,
            "dpi_training": at(&["stage2"])?,
        })
    };
    let mut out = Map::new();
    for key in ["seed", "transfer", "envs", "val_fraction", "max_training_images"] {
        if let Some(v) = old.get(key) {
            out.insert(key.into(), v.clone());
        }
    }
    out.insert("recipe".into(), recipe);
    Ok(Value::Object(out))
}

/// Today's header of a checkpoint's JSON header, whatever its age.
pub fn checkpoint_header(old: &Value) -> Value {
    let mut header = old.clone();
    let Some(fields) = header.as_object_mut() else { return header };
    let codes = fields.remove("codes").filter(|v| !v.is_null());
    let neural = fields.remove("neural").filter(|v| !v.is_null());
    let solved = match (codes, neural) {
        (Some(codes), _) => json!({ "coded": { "record_len": codes.get(0), "clusters": codes.get(1) } }),
        (None, Some(directions)) => json!({ "neural": { "directions": directions } }),
        (None, None) => return header,
    };
    fields.entry("solved").or_insert(solved);
    header
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_field_per_recipe_becomes_solved() {
        let coded = checkpoint_header(&json!({ "resolution": 4, "codes": [32, 2], "neural": null }));
        assert_eq!(coded, json!({ "resolution": 4, "solved": { "coded": { "record_len": 32, "clusters": 2 } } }));
        let neural = checkpoint_header(&json!({ "codes": null, "neural": 3 }));
        assert_eq!(neural, json!({ "solved": { "neural": { "directions": 3 } } }));
        let today = json!({ "solved": { "neural": { "directions": 3 } } });
        assert_eq!(checkpoint_header(&today), today, "today's header is left alone");
        assert_eq!(checkpoint_header(&json!({ "codes": null })), json!({}), "nothing solved");
    }
}
