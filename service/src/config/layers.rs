//! Layering TOML over the defaults, and naming the field a failure is about: the `⊕` merge,
//! the unknown-key check and the search for the value that fails to deserialise (the parent
//! module's docs give the rule).
//!
//! Contract: pure functions of TOML tables; every error names a dotted field path (or `*`).

use super::{field_error, ConfigError, ServiceConfig};

/// The field under `prefix` a core validation message is about: a leaf the user set whose name
/// is a word of the message, else any such leaf of the defaults, else the only leaf the user set
/// there, else `prefix` itself.
pub(super) fn core_field(prefix: &str, message: &str, user: Option<&toml::Table>) -> String {
    let words: Vec<&str> = message
        .split(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
        .filter(|w| !w.is_empty())
        .collect();
    let under = |table: &toml::Table| {
        let mut all = Vec::new();
        if let Some(toml::Value::Table(t)) = table.get(prefix) {
            leaves(t, prefix, &mut all);
        }
        all.into_iter()
            .map(|(dotted, path, _)| (dotted, path))
            .collect::<Vec<_>>()
    };
    let named = |leaves: &[(String, Vec<String>)]| {
        leaves
            .iter()
            .find(|(_, path)| path.last().is_some_and(|k| words.contains(&k.as_str())))
            .map(|(dotted, _)| dotted.clone())
    };
    let user_leaves = user.map(under).unwrap_or_default();
    if let Some(f) = named(&user_leaves) {
        return f;
    }
    let defaults = toml::Table::try_from(ServiceConfig::default()).unwrap_or_default();
    if let Some(f) = named(&under(&defaults)) {
        return f;
    }
    match user_leaves.as_slice() {
        [(only, _)] => only.clone(),
        _ => prefix.to_owned(),
    }
}

/// `base ⊕ over`: tables merge recursively, everything else is replaced.
pub(super) fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// The first key path of `user` that is missing from `back` (the typed config written out).
pub(super) fn first_unknown(
    user: &toml::Table,
    back: &toml::Table,
    prefix: &str,
) -> Option<String> {
    for (key, value) in user {
        let path = if prefix.is_empty() {
            key.clone()
        } else {
            format!("{prefix}.{key}")
        };
        match (value, back.get(key)) {
            (_, None) => return Some(path),
            (toml::Value::Table(u), Some(toml::Value::Table(b))) => {
                if let Some(p) = first_unknown(u, b, &path) {
                    return Some(p);
                }
            }
            _ => {}
        }
    }
    None
}

/// Every leaf (non-table value) of a table with its dotted path.
fn leaves(table: &toml::Table, prefix: &str, out: &mut Vec<(String, Vec<String>, toml::Value)>) {
    for (key, value) in table {
        let mut path: Vec<String> = if prefix.is_empty() {
            Vec::new()
        } else {
            prefix.split('.').map(str::to_owned).collect()
        };
        path.push(key.clone());
        let dotted = path.join(".");
        match value {
            toml::Value::Table(t) => leaves(t, &dotted, out),
            v => out.push((dotted, path, v.clone())),
        }
    }
}

/// Finds which of the user's values makes deserialisation fail: the first leaf that fails on its
/// own over the defaults.
pub(super) fn locate_type_error(
    defaults: &toml::Table,
    user: &toml::Table,
    e: toml::de::Error,
) -> ConfigError {
    let mut all = Vec::new();
    leaves(user, "", &mut all);
    for (dotted, path, value) in all {
        let mut single = toml::Table::new();
        let mut cursor = &mut single;
        for key in &path[..path.len() - 1] {
            cursor = match cursor
                .entry(key.clone())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            {
                toml::Value::Table(t) => t,
                _ => unreachable!("inserted a table"),
            };
        }
        cursor.insert(path[path.len() - 1].clone(), value);
        let mut merged = defaults.clone();
        merge(&mut merged, single);
        if let Err(err) = merged.try_into::<ServiceConfig>() {
            return field_error(&dotted, err.message());
        }
    }
    // A table where a value was expected (or the reverse) fails only as a whole.
    field_error("*", e.message())
}
