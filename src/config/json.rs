//! Field access on `serde_json::Value` with path-named errors.

use crate::error::{Error, Result};
use glam::{DQuat, DVec3};
use serde_json::Value;

/// A JSON object and the path that led to it (`cases[3].body_i`).
#[derive(Clone, Copy)]
pub struct Fields<'a> {
    pub path: &'a str,
    pub value: &'a Value,
}

pub fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// Short rendering of a JSON value for error messages.
pub fn show(v: &Value) -> String {
    let s = v.to_string();
    if s.len() > 60 {
        format!("{}...", &s[..57])
    } else {
        s
    }
}

impl<'a> Fields<'a> {
    pub fn new(path: &'a str, value: &'a Value) -> Result<Self> {
        if !value.is_object() {
            return Err(Error::config(path, show(value), "a JSON object"));
        }
        Ok(Self { path, value })
    }

    pub fn get(&self, key: &str) -> Option<&'a Value> {
        self.value.get(key)
    }

    pub fn required(&self, key: &str) -> Result<&'a Value> {
        self.get(key).ok_or_else(|| {
            Error::config(
                join(self.path, key),
                "missing",
                "a value (the field is required)",
            )
        })
    }

    pub fn number(&self, key: &str) -> Result<f64> {
        let v = self.required(key)?;
        number_at(&join(self.path, key), v)
    }

    pub fn string(&self, key: &str) -> Result<&'a str> {
        let v = self.required(key)?;
        v.as_str()
            .ok_or_else(|| Error::config(join(self.path, key), show(v), "a string"))
    }

    pub fn vec3(&self, key: &str) -> Result<DVec3> {
        let v = self.required(key)?;
        vec3_at(&join(self.path, key), v)
    }

    /// `[w, x, y, z]`, normalised; a zero or non-finite quaternion is an error.
    pub fn quaternion(&self, key: &str) -> Result<DQuat> {
        let path = join(self.path, key);
        let v = self.required(key)?;
        let a = numbers_at(&path, v, 4)?;
        let q = DQuat::from_xyzw(a[1], a[2], a[3], a[0]);
        // Bounded both ways before normalising: [1e200, 1e200, 0, 0] has an infinite
        // norm in f64 and normalised to zero, a silently wrong orientation.
        let len = q.length();
        if !(1e-6..=1e6).contains(&len) {
            return Err(Error::config(
                path,
                show(v),
                "a quaternion [w, x, y, z] with norm in [1e-6, 1e6] (it is normalised)",
            ));
        }
        Ok(q / len)
    }
}

pub fn number_at(path: &str, v: &Value) -> Result<f64> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(Error::config(path, show(v), "a finite number")),
    }
}

pub fn numbers_at(path: &str, v: &Value, len: usize) -> Result<Vec<f64>> {
    let arr = v
        .as_array()
        .filter(|a| a.len() == len)
        .ok_or_else(|| Error::config(path, show(v), format!("an array of {len} finite numbers")))?;
    arr.iter()
        .enumerate()
        .map(|(k, x)| number_at(&format!("{path}[{k}]"), x))
        .collect()
}

pub fn vec3_at(path: &str, v: &Value) -> Result<DVec3> {
    let a = numbers_at(path, v, 3)?;
    Ok(DVec3::new(a[0], a[1], a[2]))
}
