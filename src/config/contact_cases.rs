//! Input of `ellipdem contact FILE.json`: contact cases for cross-checks against
//! outside references (issue 2, item 7). Unknown fields are ignored.

use super::json::{join, show, Fields};
use crate::contact::walls::{Cylinder, Plane};
use crate::error::{Error, Result};
use crate::shape::{Ellipsoid, Pose};
use serde_json::Value;

/// A body of a case.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CaseBody {
    pub shape: Ellipsoid,
    pub pose: Pose,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CaseKind {
    Pair(CaseBody),
    Plane(Plane),
    Cylinder(Cylinder),
}

#[derive(Clone, Debug, PartialEq)]
pub struct ContactCase {
    /// Echoed back as given.
    pub id: Value,
    pub body_i: CaseBody,
    pub kind: CaseKind,
}

fn body(path: &str, value: &Value) -> Result<CaseBody> {
    let f = Fields::new(path, value)?;
    let axes = f.vec3("semi_axes")?;
    for (k, a) in axes.to_array().iter().enumerate() {
        if !(*a > 0.0) {
            return Err(Error::config(
                format!("{}[{k}]", join(path, "semi_axes")),
                a,
                "a positive length (m)",
            ));
        }
    }
    Ok(CaseBody {
        shape: Ellipsoid::new(axes),
        pose: Pose::new(f.vec3("center")?, f.quaternion("quaternion")?),
    })
}

fn unit(path: &str, f: &Fields, key: &str) -> Result<glam::DVec3> {
    let v = f.vec3(key)?;
    let len = v.length();
    if !(len > 0.0) {
        return Err(Error::config(
            join(path, key),
            show(f.required(key)?),
            "a non-zero vector",
        ));
    }
    Ok(v / len)
}

/// Parses the whole file. Errors name the case (`cases[i]`) and the field.
pub fn parse(text: &str) -> Result<Vec<ContactCase>> {
    let root: Value = serde_json::from_str(text).map_err(|e| Error::Input {
        context: "contact cases".into(),
        message: format!("malformed JSON: {e}"),
    })?;
    let top = Fields::new("", &root)?;
    let cases = top.required("cases")?;
    let list = cases
        .as_array()
        .ok_or_else(|| Error::config("cases", show(cases), "an array of cases"))?;
    let mut out = Vec::with_capacity(list.len());
    for (k, case) in list.iter().enumerate() {
        let path = format!("cases[{k}]");
        let f = Fields::new(&path, case)?;
        let id = f.get("id").cloned().unwrap_or(Value::from(k));
        let kind_name = f.string("kind")?;
        let body_i = body(&join(&path, "body_i"), f.required("body_i")?)?;
        let kind = match kind_name {
            "pair" => CaseKind::Pair(body(&join(&path, "body_j"), f.required("body_j")?)?),
            "plane" => {
                let ppath = join(&path, "plane");
                let p = Fields::new(&ppath, f.required("plane")?)?;
                CaseKind::Plane(Plane {
                    point: p.vec3("point")?,
                    normal: unit(&ppath, &p, "normal")?,
                })
            }
            "cylinder" => {
                let cpath = join(&path, "cylinder");
                let c = Fields::new(&cpath, f.required("cylinder")?)?;
                let radius = c.number("radius")?;
                if !(radius > 0.0) {
                    return Err(Error::config(
                        join(&cpath, "radius"),
                        radius,
                        "a positive length (m)",
                    ));
                }
                let cyl = Cylinder {
                    axis_point: c.vec3("axis_point")?,
                    axis: unit(&cpath, &c, "axis_direction")?,
                    radius,
                };
                let rel = body_i.pose.center - cyl.axis_point;
                let radial = (rel - cyl.axis * rel.dot(cyl.axis)).length();
                if radial >= radius {
                    return Err(Error::config(
                        join(&join(&path, "body_i"), "center"),
                        format!("{radial} m from the axis"),
                        format!("inside the cylinder (below its radius {radius} m)"),
                    ));
                }
                CaseKind::Cylinder(cyl)
            }
            other => {
                return Err(Error::config(
                    join(&path, "kind"),
                    format!("\"{other}\""),
                    "one of \"pair\", \"plane\", \"cylinder\"",
                ))
            }
        };
        out.push(ContactCase { id, body_i, kind });
    }
    Ok(out)
}
