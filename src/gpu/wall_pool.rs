//! Wall contact slots: a pool that each neighbour-list build hands out to the particles near a
//! wall (docs/ENGINES.md, "GPU wall slots"), the twin of the CPU's wall records
//! (`cpu::neighbours::near_wall`, `WallRecord`). A particle near wall `w` at the build gets
//! [`slots_of`] its kind (a plate's face and two rims, one for a plane or a cylinder), in wall
//! order after its other walls' slots; `record_range[i]` holds `(.., .., first slot, counts)`
//! with 2 bits of count per wall. A particle near no wall costs no slot. The histories
//! ping-pong (`wall_prev` / `wall_cur`; the pair records' stay in place): each step reads the previous
//! step's slots through its previous range, so a build that moves them carries every history
//! by (particle, wall, contact point).

use super::buffers::{self, Sizes};
use super::layout::STATE_WARM;
use super::layout::{Wall, WallForce, WallState, MAX_WALLS, SLOTS_PER_WALL, STATE_VALID};
use crate::contact::geometry::WarmPoint;
use crate::engine::{EngineSetup, Wall as SceneWall, WallHistory, WallLoad};
use crate::error::{Error, Result};
use glam::DVec3;

/// Scenes of at most this many particles get a slot for every particle at every wall (a few
/// clusters can hold them all).
pub const FULL_POOL_PARTICLES: usize = 1024;

/// Contact slots a particle near `wall` takes: the most contacts one particle can have with it.
pub fn slots_of(wall: &SceneWall) -> u32 {
    wall.max_contacts() as u32
}

// A plate's contacts fit its slots (layout::SLOTS_PER_WALL).
const _: () = assert!(crate::contact::walls::MAX_PLATE_CONTACTS == SLOTS_PER_WALL as usize);

/// The pool when every particle is near every wall.
pub fn full_wall_slots(setup: &EngineSetup) -> u64 {
    let per_particle: u64 = setup.walls.iter().map(|w| slots_of(&w.wall) as u64).sum();
    setup.particles.len() as u64 * per_particle
}

/// Wall slots in the pool by default: every one for scenes of at most [`FULL_POOL_PARTICLES`].
/// Beyond, an estimate for each wall of the particles whose centres lie in its band (within the
/// largest bounding radius and the skin, `t`), each with its [`slots_of`]:
///
/// - a cylinder: the particles inside it in the share of its section that the band covers,
///   `N (1 - (1 - t/R)^2)`, 1.5 times over for the denser layer against a wall;
/// - a plane or a plate (the particles on one side, resting on it): the hexagonal layers of
///   d_v whose centres fit in the band, `t / (0.816 d_v) + 1`, at `1.155 / d_v^2` each, over the
///   domain's section across the wall.
///
/// Each is at most `N`. With the default skin that is about 0.5 slots per particle for the
/// sphere hopper of 9000 particles at D = 20 d_v, against 4 for every slot (docs/ENGINES.md,
/// "GPU wall slots").
pub fn default_wall_slots(setup: &EngineSetup, skin: f64) -> u64 {
    let n = setup.particles.len();
    let full = full_wall_slots(setup);
    if n <= FULL_POOL_PARTICLES || full == 0 {
        return full.max(1);
    }
    let shapes = setup.particles.iter().map(|p| p.shape);
    let reach = shapes
        .clone()
        .map(|s| s.bounding_radius())
        .fold(0.0, f64::max);
    let d = shapes.map(|s| s.equivalent_diameter()).sum::<f64>() / n as f64;
    let band = reach * 1.001 + skin;
    let extent = (setup.domain_max - setup.domain_min).abs();
    // The area of the domain's section across `normal` is at most its projection.
    let section = |normal: DVec3| {
        let u = normal.abs();
        u.x * extent.y * extent.z + u.y * extent.x * extent.z + u.z * extent.x * extent.y
    };
    let layers = (band / (0.816 * d) + 1.0) * 1.155 / (d * d);
    let mut slots = 0.0;
    for spec in &setup.walls {
        let near = match &spec.wall {
            SceneWall::Plane(p) => section(p.normal) * layers,
            SceneWall::Plate(p) => section(p.normal) * layers,
            SceneWall::Cylinder(c) => {
                let inner = (1.0 - band / c.radius).max(0.0);
                1.5 * n as f64 * (1.0 - inner * inner)
            }
        };
        slots += near.min(n as f64).ceil() * slots_of(&spec.wall) as f64;
    }
    (slots as u64).clamp(1, full)
}

/// A particle's wall slots from its `record_range` entry: (wall, first slot, slots) for each
/// wall it was near at the build, in wall order.
pub fn wall_slots(range: [u32; 4], walls: usize) -> Vec<(usize, usize, usize)> {
    let mut first = range[2] as usize;
    let mut out = Vec::new();
    for w in 0..walls.min(MAX_WALLS as usize) {
        let count = ((range[3] >> (2 * w)) & 3) as usize;
        if count > 0 {
            out.push((w, first, count));
            first += count;
        }
    }
    out
}

/// The end of a particle's slots, for the check that a range lies in the pool.
fn slots_end(range: [u32; 4], walls: usize) -> usize {
    wall_slots(range, walls)
        .last()
        .map_or(0, |&(_, first, count)| first + count)
}

/// The walls on the device: their records (uniform), the slots' forces (the gather's, and the
/// lever and normal for observers) and both halves of the ping-ponged histories.
pub struct WallResources {
    pub records: Vec<Wall>,
    pub force: wgpu::Buffer,
    pub state: [wgpu::Buffer; 2],
}

impl WallResources {
    pub fn new(device: &wgpu::Device, records: Vec<Wall>, sizes: &Sizes) -> Self {
        let sb = sizes.storage_buffers();
        let size = |name: &str| sb.iter().find(|(b, _)| *b == name).map_or(16, |(_, s)| *s);
        let state =
            || buffers::storage(device, "wall_prev / wall_cur", size("wall_prev / wall_cur"));
        WallResources {
            records,
            force: buffers::storage(device, "wall_force", size("wall_force")),
            state: [state(), state()],
        }
    }
}

/// Fails when a range lies past the pool of `pool` slots (only a build that outgrew it leaves
/// one, and that build stopped the run).
pub fn check_ranges(ranges: &[[u32; 4]], walls: usize, pool: u64) -> Result<()> {
    if ranges.iter().any(|&r| slots_end(r, walls) as u64 > pool) {
        return Err(Error::Gpu(format!(
            "the wall slots of the last build do not fit the pool of {pool}: the run stopped at \
             a wall-slot overflow"
        )));
    }
    Ok(())
}

/// A list build at step `at` needed `needed` wall slots, more than the pool's `pool`.
pub fn overflow_error(at: u64, needed: u32, pool: u64, particles: usize) -> Error {
    Error::Gpu(format!(
        "wall slot overflow at step {at}: the neighbour-list build needed {needed} wall contact \
         slots for the particles near a wall, the pool holds {pool} (for {particles} particles); \
         raise gpu.wall_slots (GpuOptions::wall_slots) to at least {} and resume from the last \
         checkpoint",
        (u64::from(needed) * 5 / 4).max(u64::from(needed) + 1),
    ))
}

/// The wall loads of every particle (`centres`: their positions) from the slots' forces.
pub fn loads(
    ranges: &[[u32; 4]],
    forces: &[WallForce],
    centres: &[DVec3],
    walls: usize,
) -> Vec<WallLoad> {
    let mut loads = Vec::new();
    for (i, &range) in ranges.iter().enumerate() {
        for (w, first, count) in wall_slots(range, walls) {
            for f in &forces[first..first + count] {
                if f.contact == 1.0 {
                    loads.push(WallLoad {
                        wall: w as u32,
                        particle: i as u32,
                        point: centres[i] + super::anchor::dvec3(f.lever),
                        force: -super::anchor::dvec3(f.force),
                        normal: super::anchor::dvec3(f.normal),
                    });
                }
            }
        }
    }
    loads
}

/// The histories the next step reads (`states`: the half it reads, at the particles' current
/// ranges), those of the particles' current generations (`generations`), as f64.
pub fn histories(
    ranges: &[[u32; 4]],
    states: &[WallState],
    generations: &[u32],
    origin: DVec3,
    walls: usize,
) -> Vec<Vec<WallHistory>> {
    ranges
        .iter()
        .enumerate()
        .map(|(i, &range)| {
            let mut list = Vec::new();
            for (w, first, count) in wall_slots(range, walls) {
                for s in &states[first..first + count] {
                    if s.flags & STATE_VALID != 0 && s.generation == generations[i] {
                        list.push(WallHistory {
                            wall: w as u32,
                            point: origin + super::anchor::dvec3(s.point),
                            tangential: super::anchor::dvec3(s.tangential),
                            warm: (s.flags & STATE_WARM != 0)
                                .then(|| super::anchor::warm_point(s.warm)),
                        });
                    }
                }
            }
            list
        })
        .collect()
}

/// A restored state's wall histories as the previous step's slots: each particle's, packed in
/// id order, a wall's in the order saved (a cylinder's warm start, read from the wall's first
/// slot, is its only one), at most [`SLOTS_PER_WALL`] per wall. Returns the states and each
/// particle's (first slot, counts), the `.zw` of its range; the next step's build moves them.
pub fn restored(
    lists: &[Vec<WallHistory>],
    walls: usize,
    pool: u64,
    origin: DVec3,
) -> Result<(Vec<WallState>, Vec<[u32; 2]>)> {
    let warm3 = |w: &WarmPoint| super::anchor::vec3(w.body_offset);
    let mut states = Vec::new();
    let mut layout = Vec::with_capacity(lists.len());
    for (i, list) in lists.iter().enumerate() {
        let mut by_wall: Vec<Vec<&WallHistory>> = vec![Vec::new(); walls];
        for h in list {
            let w = h.wall as usize;
            if w >= walls || by_wall[w].len() >= SLOTS_PER_WALL as usize {
                return Err(Error::Input {
                    context: "checkpoint".into(),
                    message: format!(
                        "particle {i} holds a history of wall {w}: the scene has {walls} walls \
                         with at most {SLOTS_PER_WALL} contacts each"
                    ),
                });
            }
            by_wall[w].push(h);
        }
        let first = states.len() as u32;
        let mut counts = 0u32;
        for (w, histories) in by_wall.iter().enumerate() {
            counts |= (histories.len() as u32) << (2 * w);
            states.extend(histories.iter().map(|h| WallState {
                warm: h.warm.as_ref().map_or([0.0; 3], warm3),
                tangential: super::anchor::vec3(h.tangential),
                point: super::anchor::vec3(h.point - origin),
                flags: STATE_VALID | if h.warm.is_some() { STATE_WARM } else { 0 },
                generation: 0,
            }));
        }
        layout.push([first, counts]);
    }
    if states.len() as u64 > pool {
        return Err(Error::Gpu(format!(
            "the checkpoint holds {} wall histories, more than the GPU's {pool} wall slots; raise \
             gpu.wall_slots (GpuOptions::wall_slots) to at least {}",
            states.len(),
            states.len()
        )));
    }
    Ok((states, layout))
}
