//! WGSL sources, their assembly into pipeline modules, and the override constants that specialise
//! the pipelines per scene.
//!
//! Every module is a plain concatenation: `shaders/common/*.wgsl`, then the kernel family's
//! files. Scene specialisation is of two kinds:
//! - composed shape variants: a scene of spheres only is assembled from
//!   `geometry_sphere.wgsl` (closed forms) and its modules contain no deepest-point solver at
//!   all; a scene with ellipsoids adds `deepest_point.wgsl`, `rim.wgsl`, `geometry_ellipsoid.wgsl`;
//! - override constants ([`Specialization::constants`]): rolling friction present, which wall
//!   kinds exist, capacities, solver caps and tolerances; the driver folds the dead branches.

pub const TYPES_WGSL: &str = include_str!("../../shaders/common/types.wgsl");
pub const OVERRIDES_WGSL: &str = include_str!("../../shaders/common/overrides.wgsl");
pub const QUAT_WGSL: &str = include_str!("../../shaders/common/quat.wgsl");
pub const LINALG_WGSL: &str = include_str!("../../shaders/common/linalg.wgsl");
pub const ELLIPSOID_WGSL: &str = include_str!("../../shaders/common/ellipsoid.wgsl");
pub const ANCHOR_WGSL: &str = include_str!("../../shaders/common/anchor.wgsl");
pub const DISPATCH_WGSL: &str = include_str!("../../shaders/common/dispatch.wgsl");
pub const BINDINGS_WGSL: &str = include_str!("../../shaders/common/bindings.wgsl");
pub const INTEGRATE_WGSL: &str = include_str!("../../shaders/integrate.wgsl");
pub const HASH_WGSL: &str = include_str!("../../shaders/hash.wgsl");
pub const SCAN_WGSL: &str = include_str!("../../shaders/scan.wgsl");
pub const PAIR_SEARCH_WGSL: &str = include_str!("../../shaders/pair_search.wgsl");
pub const LIST_REBUILD_WGSL: &str = include_str!("../../shaders/list_rebuild.wgsl");
pub const CONTACT_DETECT_WGSL: &str = include_str!("../../shaders/contact_detect.wgsl");
pub const DEEPEST_POINT_WGSL: &str = include_str!("../../shaders/deepest_point.wgsl");
pub const RIM_WGSL: &str = include_str!("../../shaders/rim.wgsl");
pub const GEOMETRY_SPHERE_WGSL: &str = include_str!("../../shaders/geometry_sphere.wgsl");
pub const GEOMETRY_ELLIPSOID_WGSL: &str = include_str!("../../shaders/geometry_ellipsoid.wgsl");
pub const CONTACT_FORCE_WGSL: &str = include_str!("../../shaders/contact_force.wgsl");
pub const CONTACT_PAIRS_WGSL: &str = include_str!("../../shaders/contact_pairs.wgsl");
pub const WALLS_WGSL: &str = include_str!("../../shaders/walls.wgsl");
pub const GATHER_WGSL: &str = include_str!("../../shaders/gather.wgsl");
pub const PROBE_WGSL: &str = include_str!("../../shaders/probe.wgsl");

/// Threads per workgroup of the prefix scan (each handles 4 cell counts).
pub const SCAN_WORKGROUP_SIZE: u32 = 256;
/// Cell counts per scan block.
pub const SCAN_BLOCK: u32 = SCAN_WORKGROUP_SIZE * 4;

/// Which geometry the pipelines of a scene contain.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ShapeVariant {
    /// Every particle is a sphere: closed forms only, no deepest-point solver in any module.
    Spheres,
    /// Some particle is not a sphere.
    Ellipsoids,
}

/// The compute kernels, one entry point each.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    KickDrift,
    RebuildDecide,
    HashCount,
    ScanReduce,
    ScanBlockSums,
    ScanApply,
    HashScatter,
    CellSort,
    PairSearch,
    ListAlloc,
    ListLink,
    PairContacts,
    WallContacts,
    GatherKick,
    ContactProbe,
}

impl Kernel {
    pub const ENGINE: [Kernel; 14] = [
        Kernel::KickDrift,
        Kernel::RebuildDecide,
        Kernel::HashCount,
        Kernel::ScanReduce,
        Kernel::ScanBlockSums,
        Kernel::ScanApply,
        Kernel::HashScatter,
        Kernel::CellSort,
        Kernel::PairSearch,
        Kernel::ListAlloc,
        Kernel::ListLink,
        Kernel::PairContacts,
        Kernel::WallContacts,
        Kernel::GatherKick,
    ];

    pub fn entry_point(self) -> &'static str {
        match self {
            Kernel::KickDrift => "kick_drift",
            Kernel::RebuildDecide => "rebuild_decide",
            Kernel::HashCount => "hash_count",
            Kernel::ScanReduce => "scan_reduce",
            Kernel::ScanBlockSums => "scan_block_sums",
            Kernel::ScanApply => "scan_apply",
            Kernel::HashScatter => "hash_scatter",
            Kernel::CellSort => "cell_sort",
            Kernel::PairSearch => "pair_search",
            Kernel::ListAlloc => "list_alloc",
            Kernel::ListLink => "list_link",
            Kernel::PairContacts => "pair_contacts",
            Kernel::WallContacts => "wall_contacts",
            Kernel::GatherKick => "gather_kick",
            Kernel::ContactProbe => "contact_probe",
        }
    }

    /// Whether the module depends on the shape variant.
    pub fn has_shape_variant(self) -> bool {
        matches!(
            self,
            Kernel::PairContacts | Kernel::WallContacts | Kernel::ContactProbe
        )
    }
}

/// The shape variant's files, in dependency order.
fn shape_sources(variant: ShapeVariant) -> &'static [&'static str] {
    match variant {
        ShapeVariant::Spheres => &[CONTACT_DETECT_WGSL, GEOMETRY_SPHERE_WGSL],
        ShapeVariant::Ellipsoids => &[
            CONTACT_DETECT_WGSL,
            DEEPEST_POINT_WGSL,
            RIM_WGSL,
            GEOMETRY_ELLIPSOID_WGSL,
        ],
    }
}

/// The assembled WGSL module of `kernel` for `variant`: common files, then the kernel family.
pub fn kernel_source(kernel: Kernel, variant: ShapeVariant) -> String {
    let mut parts: Vec<&str> = vec![
        TYPES_WGSL,
        OVERRIDES_WGSL,
        QUAT_WGSL,
        LINALG_WGSL,
        ELLIPSOID_WGSL,
        ANCHOR_WGSL,
        DISPATCH_WGSL,
    ];
    if kernel != Kernel::ContactProbe {
        parts.push(BINDINGS_WGSL);
    }
    match kernel {
        Kernel::KickDrift => parts.push(INTEGRATE_WGSL),
        Kernel::RebuildDecide => parts.push(LIST_REBUILD_WGSL),
        Kernel::HashCount | Kernel::HashScatter | Kernel::CellSort => parts.push(HASH_WGSL),
        Kernel::ScanReduce | Kernel::ScanBlockSums | Kernel::ScanApply => parts.push(SCAN_WGSL),
        // list_alloc, beside pair_search, prefix-sums with the scan's workgroup function.
        Kernel::PairSearch | Kernel::ListAlloc | Kernel::ListLink => {
            parts.push(SCAN_WGSL);
            parts.push(PAIR_SEARCH_WGSL);
        }
        Kernel::PairContacts => {
            parts.extend_from_slice(shape_sources(variant));
            parts.push(CONTACT_FORCE_WGSL);
            parts.push(CONTACT_PAIRS_WGSL);
        }
        Kernel::WallContacts => {
            parts.extend_from_slice(shape_sources(variant));
            parts.push(CONTACT_FORCE_WGSL);
            parts.push(WALLS_WGSL);
        }
        Kernel::GatherKick => parts.push(GATHER_WGSL),
        Kernel::ContactProbe => {
            parts.extend_from_slice(shape_sources(variant));
            parts.push(PROBE_WGSL);
        }
    }
    parts.join("\n")
}

/// The override constants of one scene (their only definition: `overrides.wgsl` declares them
/// without defaults).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Specialization {
    pub variant: ShapeVariant,
    pub workgroup_size: u32,
    /// Position quantum (m), a power of two.
    pub quantum: f64,
    pub neighbour_capacity: u32,
    /// Neighbour skin (m) and the displacement since the last build that triggers the next
    /// (gpu::list_rebuild::skin_trigger); `rebuild_every_step` builds at every step instead.
    pub skin: f64,
    pub skin_trigger: f64,
    pub rebuild_every_step: bool,
    pub has_rolling: bool,
    pub has_plane: bool,
    pub has_cylinder: bool,
    pub has_plate: bool,
    /// `OVERLAP_PROJECTED` or `OVERLAP_DEEPEST_DISTANCE`.
    pub overlap_definition: u32,
    pub newton_tolerance: f32,
    pub max_newton_iterations: u32,
    pub secular_tolerance: f32,
    pub max_secular_iterations: u32,
    pub max_overlap_fraction: f64,
    /// [`super::GpuOptions::test_trig_error`]: 0 outside its test.
    pub test_trig_error: f32,
}

impl Specialization {
    /// Values for `PipelineCompilationOptions::constants`, keyed by the names in overrides.wgsl.
    pub fn constants(&self) -> Vec<(&'static str, f64)> {
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        vec![
            ("WORKGROUP_SIZE", self.workgroup_size as f64),
            ("SCAN_WORKGROUP_SIZE", SCAN_WORKGROUP_SIZE as f64),
            ("QUANTUM", self.quantum),
            ("NEIGHBOUR_CAPACITY", self.neighbour_capacity as f64),
            ("SKIN", self.skin),
            ("SKIN_TRIGGER", self.skin_trigger),
            ("REBUILD_EVERY_STEP", flag(self.rebuild_every_step)),
            ("HAS_ROLLING", flag(self.has_rolling)),
            ("HAS_PLANE", flag(self.has_plane)),
            ("HAS_CYLINDER", flag(self.has_cylinder)),
            ("HAS_PLATE", flag(self.has_plate)),
            ("OVERLAP_DEFINITION", self.overlap_definition as f64),
            ("NEWTON_TOLERANCE", self.newton_tolerance as f64),
            ("MAX_NEWTON_ITERATIONS", self.max_newton_iterations as f64),
            ("SECULAR_TOLERANCE", self.secular_tolerance as f64),
            ("MAX_SECULAR_ITERATIONS", self.max_secular_iterations as f64),
            ("MAX_OVERLAP_FRACTION", self.max_overlap_fraction),
            ("TEST_TRIG_ERROR", self.test_trig_error as f64),
            (
                "ROLLING_REGULARISATION_CONTACTS",
                crate::contact::law::ROLLING_REGULARISATION_CONTACTS,
            ),
        ]
    }
}
