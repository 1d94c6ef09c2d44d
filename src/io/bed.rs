//! Settled beds from other codes: a LIGGGHTS/LAMMPS text dump of spheres
//! (`ITEM: ATOMS id type x y z radius`, columns in any order, `id` and `type`
//! optional), read so that a discharge can start from exactly the bed another code
//! settled (docs/ENGINES.md, "Beds from other codes").

use crate::error::{Error, Result};
use glam::DVec3;
use std::path::Path;

/// One particle of a bed: centre (m) and radius (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BedParticle {
    pub position: DVec3,
    pub radius: f64,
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
        let particle = BedParticle {
            position: DVec3::new(number(x)?, number(y)?, number(z)?),
            radius: number(r)?,
        };
        if particle.radius <= 0.0 {
            return Err(bad(
                path,
                k + 1,
                format!("radius = {} must be > 0", particle.radius),
            ));
        }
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
}
