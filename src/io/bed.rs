//! Settled beds in the LIGGGHTS/LAMMPS text dump format (`ITEM: ATOMS id type x y z
//! radius ...`, columns in any order, `id` and `type` optional), read so that a
//! discharge can start from exactly the bed another code (or `ellipdem fill`) settled
//! (docs/ENGINES.md, "Beds from other codes"). Ellipsoids add the semi-axes
//! `shapex shapey shapez` (m, LIGGGHTS' superquadric convention) and the orientation
//! `quatw quati quatj quatk` (LAMMPS' names); without them a particle is a sphere
//! of `radius` in the identity orientation. [`write_dump`] writes every column with
//! Rust's shortest round-trip formatting, so a bed reads back bit for bit.

use crate::error::{Error, Result};
use glam::{DQuat, DVec3};
use std::fmt::Write as _;
use std::path::Path;

/// One particle of a bed: centre (m), semi-axes (m) and orientation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BedParticle {
    pub position: DVec3,
    /// The bounding radius: the sphere's radius, or the largest semi-axis.
    pub radius: f64,
    pub semi_axes: DVec3,
    pub orientation: DQuat,
}

/// Writes `particles` (in id order) as a dump at `step`, with the columns
/// [`parse_dump`] reads back: `id type x y z radius shapex shapey shapez quatw quati
/// quatj quatk`. `bounds` is the box, `[min, max]` (m).
pub fn write_dump(
    path: &Path,
    step: u64,
    bounds: [DVec3; 2],
    particles: &[BedParticle],
) -> Result<()> {
    let [lo, hi] = bounds;
    let mut text = format!(
        "ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{}\nITEM: BOX BOUNDS ff ff ff\n\
         {} {}\n{} {}\n{} {}\nITEM: ATOMS id type x y z radius shapex shapey shapez quatw quati quatj quatk\n",
        particles.len(),
        lo.x,
        hi.x,
        lo.y,
        hi.y,
        lo.z,
        hi.z
    );
    for (k, p) in particles.iter().enumerate() {
        let (x, a, q) = (p.position, p.semi_axes, p.orientation);
        let _ = writeln!(
            text,
            "{} 1 {} {} {} {} {} {} {} {} {} {} {}",
            k + 1,
            x.x,
            x.y,
            x.z,
            p.radius,
            a.x,
            a.y,
            a.z,
            q.w,
            q.x,
            q.y,
            q.z
        );
    }
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

fn bad(path: &Path, line: usize, message: String) -> Error {
    Error::Input {
        context: format!("bed {}:{line}", path.display()),
        message,
    }
}

/// Reads the first snapshot of a dump file, ordered by `id` where the dump has one.
pub fn read_dump(path: &Path) -> Result<Vec<BedParticle>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_dump(&text, path)
}

/// [`read_dump`] on the text of a dump.
pub fn parse_dump(text: &str, path: &Path) -> Result<Vec<BedParticle>> {
    let lines: Vec<&str> = text.lines().collect();
    let find = |item: &str| lines.iter().position(|l| l.trim_start().starts_with(item));
    let count_at = find("ITEM: NUMBER OF ATOMS").ok_or_else(|| {
        bad(
            path,
            1,
            "no `ITEM: NUMBER OF ATOMS` line: not a LIGGGHTS/LAMMPS dump".into(),
        )
    })?;
    let count: usize = lines
        .get(count_at + 1)
        .and_then(|l| l.trim().parse().ok())
        .ok_or_else(|| {
            bad(
                path,
                count_at + 2,
                "the atom count is not an integer".into(),
            )
        })?;
    let header_at = find("ITEM: ATOMS")
        .ok_or_else(|| bad(path, 1, "no `ITEM: ATOMS ...` header line".into()))?;
    let columns: Vec<&str> = lines[header_at]
        .trim_start()
        .trim_start_matches("ITEM: ATOMS")
        .split_whitespace()
        .collect();
    let column = |name: &str| columns.iter().position(|c| *c == name);
    let (Some(x), Some(y), Some(z), Some(r)) =
        (column("x"), column("y"), column("z"), column("radius"))
    else {
        return Err(bad(
            path,
            header_at + 1,
            format!(
                "the ATOMS header lists {columns:?}; it needs x, y, z and radius (unscaled coordinates)"
            ),
        ));
    };
    let id = column("id");
    let all = |names: &[&str]| names.iter().map(|n| column(n)).collect::<Option<Vec<_>>>();
    let shape = all(&["shapex", "shapey", "shapez"]).map(|c| [c[0], c[1], c[2]]);
    let quaternion = all(&["quatw", "quati", "quatj", "quatk"]).map(|c| [c[0], c[1], c[2], c[3]]);
    let mut rows = Vec::with_capacity(count);
    for (k, line) in lines.iter().enumerate().skip(header_at + 1).take(count) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() < columns.len() {
            return Err(bad(
                path,
                k + 1,
                format!(
                    "{} values where the header names {} columns",
                    fields.len(),
                    columns.len()
                ),
            ));
        }
        let number = |c: usize| -> Result<f64> {
            fields[c]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    bad(
                        path,
                        k + 1,
                        format!("`{}` = {:?} is not a finite number", columns[c], fields[c]),
                    )
                })
        };
        let radius = number(r)?;
        let semi_axes = match shape {
            Some([sx, sy, sz]) => DVec3::new(number(sx)?, number(sy)?, number(sz)?),
            None => DVec3::splat(radius),
        };
        let orientation = match quaternion {
            Some([qw, qi, qj, qk]) => {
                DQuat::from_xyzw(number(qi)?, number(qj)?, number(qk)?, number(qw)?)
            }
            None => DQuat::IDENTITY,
        };
        if radius <= 0.0 || semi_axes.min_element() <= 0.0 {
            return Err(bad(
                path,
                k + 1,
                format!("radius = {radius} and semi-axes {semi_axes} must be > 0"),
            ));
        }
        // A written bed holds unit quaternions to rounding; anything else was edited.
        if (orientation.length() - 1.0).abs() > 1e-9 {
            return Err(bad(
                path,
                k + 1,
                format!(
                    "quaternion (quatw quati quatj quatk) = {orientation} has norm {}; it must be 1 within 1e-9",
                    orientation.length()
                ),
            ));
        }
        let particle = BedParticle {
            position: DVec3::new(number(x)?, number(y)?, number(z)?),
            radius,
            semi_axes,
            orientation,
        };
        let key = match id {
            Some(c) => number(c)?,
            None => k as f64,
        };
        rows.push((key, particle));
    }
    if rows.len() != count {
        return Err(bad(
            path,
            lines.len(),
            format!(
                "the dump announces {count} atoms but holds {} rows",
                rows.len()
            ),
        ));
    }
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(rows.into_iter().map(|(_, p)| p).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    const DUMP: &str = "ITEM: TIMESTEP\n100\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS ff ff ff\n\
        -0.05 0.05\n-0.05 0.05\n0 0.3\nITEM: ATOMS id type x y z radius\n\
        2 1 0.01 0.0 0.0025 0.0025\n1 1 0.0 0.0 0.0025 0.0025\n";

    #[test]
    fn reads_by_id_and_rejects_bad_rows() {
        let p = Path::new("bed.dump");
        let bed = parse_dump(DUMP, p).unwrap();
        assert_eq!(bed.len(), 2);
        assert_eq!(bed[0].position, DVec3::new(0.0, 0.0, 0.0025));
        assert_eq!(bed[1].position.x, 0.01);
        let short = DUMP.replace("NUMBER OF ATOMS\n2", "NUMBER OF ATOMS\n3");
        assert!(parse_dump(&short, p)
            .unwrap_err()
            .to_string()
            .contains("announces 3 atoms"));
        let nan = DUMP.replace("0.01 0.0 0.0025", "nan 0.0 0.0025");
        assert!(parse_dump(&nan, p)
            .unwrap_err()
            .to_string()
            .contains("`x` = \"nan\""));
        let no_radius = DUMP.replace("z radius", "z");
        assert!(parse_dump(&no_radius, p)
            .unwrap_err()
            .to_string()
            .contains("needs x, y, z and radius"));
    }

    /// What `write_dump` writes, `parse_dump` reads back bit for bit, ellipsoids
    /// included; a quaternion that is not unit is refused.
    #[test]
    fn written_beds_read_back_bitwise() {
        let path =
            std::env::temp_dir().join(format!("ellipdem-bed-io-{}.dump", std::process::id()));
        let q = DQuat::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 2.7);
        let particles = vec![
            BedParticle {
                position: DVec3::new(0.1 / 3.0, -2e-3, 7.123456789e-3),
                radius: 0.004,
                semi_axes: DVec3::new(0.002, 0.002, 0.004),
                orientation: q,
            },
            BedParticle {
                position: DVec3::new(-0.01, 1.0 / 7.0, 0.02),
                radius: 0.004,
                semi_axes: DVec3::new(0.002, 0.002, 0.004),
                orientation: DQuat::IDENTITY,
            },
        ];
        let bounds = [DVec3::new(-0.05, -0.05, 0.0), DVec3::new(0.05, 0.05, 0.2)];
        write_dump(&path, 42, bounds, &particles).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(parse_dump(&text, &path).unwrap(), particles);
        let skewed = text.replacen(&format!(" {} ", q.w), &format!(" {} ", 2.0 * q.w), 1);
        let error = parse_dump(&skewed, &path).unwrap_err().to_string();
        assert!(
            error.contains("quatw quati quatj quatk") && error.contains("norm"),
            "{error}"
        );
        let _ = std::fs::remove_file(&path);
    }
}
