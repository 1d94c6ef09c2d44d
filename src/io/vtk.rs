//! ParaView snapshots: one VTU (XML unstructured grid of vertices) per snapshot and a
//! PVD collection listing them with their times.
//!
//! Point data per active particle: `id`, `quaternion` (w, x, y, z, body to world),
//! `shape_tensor` = `R diag(2 a) R^T` (symmetric; its eigenvalues are the full axis
//! lengths, so ParaView's Tensor Glyph filter with the default sphere source of
//! diameter 1, "Extract eigenvalues" on, draws each particle at its true size and
//! orientation), `semi_axes`, `velocity`, `angular_velocity`, `speed` and
//! `height_band` (layer of the settled bed the particle started in, for colouring;
//! -1 for particles recycled to the top).

use crate::engine::Snapshot;
use crate::error::{Error, Result};
use crate::shape::Ellipsoid;
use glam::DMat3;
use std::fmt::Write as _;
use std::path::Path;

fn data_array(
    out: &mut String,
    name: &str,
    kind: &str,
    components: usize,
    values: impl Iterator<Item = String>,
) {
    let _ = writeln!(
        out,
        r#"        <DataArray type="{kind}" Name="{name}" NumberOfComponents="{components}" format="ascii">"#
    );
    let mut line = String::new();
    for (k, v) in values.enumerate() {
        line.push_str(&v);
        line.push(' ');
        if k % 12 == 11 {
            out.push_str("          ");
            out.push_str(line.trim_end());
            out.push('\n');
            line.clear();
        }
    }
    if !line.is_empty() {
        out.push_str("          ");
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out.push_str("        </DataArray>\n");
}

/// Writes the active particles of `snapshot` as a VTU file.
pub fn write_vtu(
    path: &Path,
    snapshot: &Snapshot,
    shape: &Ellipsoid,
    height_band: &[i32],
) -> Result<()> {
    let ids: Vec<usize> = (0..snapshot.position.len())
        .filter(|&i| snapshot.active[i])
        .collect();
    let n = ids.len();
    let mut out = String::with_capacity(400 * n + 2000);
    out.push_str("<?xml version=\"1.0\"?>\n");
    out.push_str("<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n");
    out.push_str("  <UnstructuredGrid>\n");
    let _ = writeln!(
        out,
        "    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">"
    );
    out.push_str(
        "      <PointData Scalars=\"speed\" Vectors=\"velocity\" Tensors=\"shape_tensor\">\n",
    );
    let f = |x: f64| format!("{x:.9e}");
    data_array(
        &mut out,
        "id",
        "Int32",
        1,
        ids.iter().map(|i| i.to_string()),
    );
    data_array(
        &mut out,
        "quaternion",
        "Float64",
        4,
        ids.iter().flat_map(|&i| {
            let q = snapshot.orientation[i];
            [q.w, q.x, q.y, q.z].map(f)
        }),
    );
    data_array(
        &mut out,
        "shape_tensor",
        "Float64",
        9,
        ids.iter().flat_map(|&i| {
            let r = DMat3::from_quat(snapshot.orientation[i]);
            let t = r * DMat3::from_diagonal(2.0 * shape.semi_axes) * r.transpose();
            t.to_cols_array().map(f)
        }),
    );
    data_array(
        &mut out,
        "semi_axes",
        "Float64",
        3,
        ids.iter().flat_map(|_| shape.semi_axes.to_array().map(f)),
    );
    data_array(
        &mut out,
        "velocity",
        "Float64",
        3,
        ids.iter()
            .flat_map(|&i| snapshot.velocity[i].to_array().map(f)),
    );
    data_array(
        &mut out,
        "angular_velocity",
        "Float64",
        3,
        ids.iter()
            .flat_map(|&i| snapshot.angular_velocity[i].to_array().map(f)),
    );
    data_array(
        &mut out,
        "speed",
        "Float64",
        1,
        ids.iter().map(|&i| f(snapshot.velocity[i].length())),
    );
    data_array(
        &mut out,
        "height_band",
        "Int32",
        1,
        ids.iter()
            .map(|&i| height_band.get(i).copied().unwrap_or(-1).to_string()),
    );
    out.push_str("      </PointData>\n      <Points>\n");
    data_array(
        &mut out,
        "position",
        "Float64",
        3,
        ids.iter()
            .flat_map(|&i| snapshot.position[i].to_array().map(f)),
    );
    out.push_str("      </Points>\n      <Cells>\n");
    data_array(
        &mut out,
        "connectivity",
        "Int64",
        1,
        (0..n).map(|k| k.to_string()),
    );
    data_array(
        &mut out,
        "offsets",
        "Int64",
        1,
        (1..=n).map(|k| k.to_string()),
    );
    // VTK_VERTEX = 1
    data_array(
        &mut out,
        "types",
        "UInt8",
        1,
        (0..n).map(|_| "1".to_string()),
    );
    out.push_str("      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    std::fs::write(path, out).map_err(|e| Error::io(path, e))
}

/// A PVD collection of snapshot files with their simulated times.
pub fn write_pvd(path: &Path, entries: &[(f64, String)]) -> Result<()> {
    let mut out = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\">\n  <Collection>\n",
    );
    for (t, file) in entries {
        let _ = writeln!(
            out,
            "    <DataSet timestep=\"{t:.9e}\" part=\"0\" file=\"{file}\"/>"
        );
    }
    out.push_str("  </Collection>\n</VTKFile>\n");
    std::fs::write(path, out).map_err(|e| Error::io(path, e))
}
