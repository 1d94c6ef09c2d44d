//! Input of `ellipdem contact FILE.json`: contact cases for cross-checks against
//! outside references. Unknown fields are ignored. Bodies are held to the engine's
//! range (semi-axes from [`MIN_SEMI_AXIS`] to [`MAX_SEMI_AXIS`], aspect ratios from
//! 0.2 to 5, finite quaternions of sensible norm), and a case whose bodies overlap
//! beyond the contact model's range (coincident centres, one body inside the other)
//! is an error, so the answer is never a quiet "no contact". Both backends read cases
//! through this parser.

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

/// Smallest and largest semi-axis accepted (m): grains from a micrometre to ten metres,
/// well inside f64's range for the squared and inverse-squared axes the solver forms.
pub const MIN_SEMI_AXIS: f64 = 1e-6;
pub const MAX_SEMI_AXIS: f64 = 10.0;

/// Largest ratio of a body's longest to shortest semi-axis: the scenes' aspect-ratio
/// range 0.2 to 5.
pub const MAX_AXIS_RATIO: f64 = 5.0;

/// The contact model's range: overlaps up to this fraction of the smaller minimum
/// semi-axis (the engines stop a run beyond it; `cpu::MAX_OVERLAP_FRACTION`).
pub const MAX_OVERLAP_FRACTION: f64 = 0.5;

fn body(path: &str, value: &Value) -> Result<CaseBody> {
    let f = Fields::new(path, value)?;
    let axes = f.vec3("semi_axes")?;
    for (k, a) in axes.to_array().iter().enumerate() {
        if !(MIN_SEMI_AXIS..=MAX_SEMI_AXIS).contains(a) {
            return Err(Error::config(
                format!("{}[{k}]", join(path, "semi_axes")),
                format!("{a:e}"),
                format!("a length in [{MIN_SEMI_AXIS:e}, {MAX_SEMI_AXIS}] m"),
            ));
        }
    }
    let ratio = axes.max_element() / axes.min_element();
    if ratio > MAX_AXIS_RATIO {
        return Err(Error::config(
            join(path, "semi_axes"),
            format!("[{}, {}, {}] (ratio {ratio:.3})", axes.x, axes.y, axes.z),
            format!(
                "a longest-to-shortest ratio of at most {MAX_AXIS_RATIO} (aspect ratio 0.2 to 5)"
            ),
        ));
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
        let id = case.get("id").cloned().unwrap_or(Value::from(k));
        out.push(parse_case(&path, case, id.clone()).map_err(|e| name_case(e, &id))?);
    }
    Ok(out)
}

/// A case's error also names the case's `id`, as the user wrote it.
fn name_case(error: Error, id: &Value) -> Error {
    match error {
        Error::Config {
            field,
            value,
            allowed,
        } => Error::Config {
            field,
            value: format!("{value} (case id {id})"),
            allowed,
        },
        other => other,
    }
}

fn parse_case(path: &str, case: &Value, id: Value) -> Result<ContactCase> {
    let f = Fields::new(path, case)?;
    let kind_name = f.string("kind")?;
    let body_i = body(&join(path, "body_i"), f.required("body_i")?)?;
    let kind = match kind_name {
        "pair" => {
            let body_j = body(&join(path, "body_j"), f.required("body_j")?)?;
            check_pair_depth(path, &body_i, &body_j)?;
            CaseKind::Pair(body_j)
        }
        "plane" => {
            let ppath = join(path, "plane");
            let p = Fields::new(&ppath, f.required("plane")?)?;
            let plane = Plane {
                point: p.vec3("point")?,
                normal: unit(&ppath, &p, "normal")?,
            };
            check_wall_depth(
                path,
                &body_i,
                (body_i.pose.center - plane.point).dot(plane.normal),
            )?;
            CaseKind::Plane(plane)
        }
        "cylinder" => {
            let cpath = join(path, "cylinder");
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
                    join(&join(path, "body_i"), "center"),
                    format!("{radial} m from the axis"),
                    format!("inside the cylinder (below its radius {radius} m)"),
                ));
            }
            check_wall_depth(path, &body_i, radius - radial)?;
            CaseKind::Cylinder(cyl)
        }
        other => {
            return Err(Error::config(
                join(path, "kind"),
                format!("\"{other}\""),
                "one of \"pair\", \"plane\", \"cylinder\"",
            ))
        }
    };
    Ok(ContactCase { id, body_i, kind })
}

/// Each body contains the sphere of its smallest semi-axis `b` about its centre. When
/// those spheres alone overlap by more than the model's range, so do the bodies
/// (penetration only grows with the bodies): coincident centres, a small body inside a
/// large one. The deepest-point solve has no meaningful answer there.
fn check_pair_depth(path: &str, i: &CaseBody, j: &CaseBody) -> Result<()> {
    let (bi, bj) = (
        i.shape.semi_axes.min_element(),
        j.shape.semi_axes.min_element(),
    );
    let closest = bi + bj - MAX_OVERLAP_FRACTION * bi.min(bj);
    let distance = (j.pose.center - i.pose.center).length();
    if distance >= closest {
        return Ok(());
    }
    Err(Error::config(
        join(&join(path, "body_j"), "center"),
        format!("{distance} m from body_i's centre"),
        format!(
            "at least {closest} m: closer, the bodies' inscribed spheres alone overlap by more than \
             the contact model's range ({MAX_OVERLAP_FRACTION} of the smaller minimum semi-axis), \
             as with coincident centres or one body inside the other"
        ),
    ))
}

/// The same for a wall: the centre at least `b (1 - MAX_OVERLAP_FRACTION)` from it on
/// the free side (`clearance`: signed distance from the wall, positive on the free side).
fn check_wall_depth(path: &str, i: &CaseBody, clearance: f64) -> Result<()> {
    let b = i.shape.semi_axes.min_element();
    let least = (1.0 - MAX_OVERLAP_FRACTION) * b;
    if clearance >= least {
        return Ok(());
    }
    Err(Error::config(
        join(&join(path, "body_i"), "center"),
        format!("{clearance} m from the wall"),
        format!(
            "at least {least} m on the free side: closer, the body's inscribed sphere alone \
             overlaps the wall by more than the contact model's range ({MAX_OVERLAP_FRACTION} of \
             its minimum semi-axis)"
        ),
    ))
}

#[cfg(test)]
mod tests {
    #[test]
    fn overlap_range_is_the_engines() {
        assert_eq!(
            super::MAX_OVERLAP_FRACTION,
            crate::cpu::MAX_OVERLAP_FRACTION
        );
    }
}
