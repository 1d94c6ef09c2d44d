//! The table of a scene's distinct bodies (docs/ENGINES.md, "GPU memory"): each particle's
//! `Particle::body` indexes one `Body` record (shape, inertia, mass, the split sphere radius)
//! shared by every particle with the same record bit for bit, instead of a 48 B record per
//! particle. A monodisperse scene has one entry; a scene of distinct shapes has one per
//! particle, as before. The kernels read the same values either way, so results do not change.

use super::layout::Body;
use std::collections::HashMap;

/// The distinct records of `bodies` in order of first appearance, and each particle's index
/// into them.
pub fn body_table(bodies: &[Body]) -> (Vec<Body>, Vec<u32>) {
    let mut table: Vec<Body> = Vec::new();
    let mut seen: HashMap<&[u8], u32> = HashMap::new();
    let index = bodies
        .iter()
        .map(|b| {
            *seen.entry(bytemuck::bytes_of(b)).or_insert_with(|| {
                table.push(*b);
                table.len() as u32 - 1
            })
        })
        .collect();
    (table, index)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_records_share_an_entry_in_first_appearance_order() {
        let a = Body {
            semi_axes: [1.0, 1.0, 1.0, 1.0],
            ..Body::default()
        };
        let b = Body {
            semi_axes: [1.0, 1.0, 2.0, 2.0],
            ..Body::default()
        };
        let (table, index) = body_table(&[b, a, b, b, a]);
        assert_eq!(table, vec![b, a]);
        assert_eq!(index, vec![0, 1, 0, 0, 1]);
        // -0.0 and 0.0 are different bit patterns, so different records.
        let c = Body {
            radius_rem: -0.0,
            ..a
        };
        assert_eq!(body_table(&[a, c]).0.len(), 2);
    }
}
