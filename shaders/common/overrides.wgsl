// Pipeline-overridable constants. Their values exist once, in Rust (gpu::shaders::Specialization),
// and reach every pipeline through PipelineCompilationOptions::constants; none has a default
// here, so a pipeline built without one fails loudly instead of running on a stale value.

override WORKGROUP_SIZE: u32;          // threads per workgroup of the per-particle kernels
override SCAN_WORKGROUP_SIZE: u32;     // threads per workgroup of the prefix scan
override QUANTUM: f32;                 // position quantum (m), a power of two (anchor.wgsl)
override NEIGHBOUR_CAPACITY: u32;      // candidate partners per particle (pair_search.wgsl)
override SKIN: f32;                    // neighbour skin (m): lists hold bounding spheres within it
override SKIN_TRIGGER: f32;            // displacement since the build (m) that forces a rebuild
override REBUILD_EVERY_STEP: bool;     // build every step (the reference of the skin's tests)
override HAS_ROLLING: bool;            // any rolling friction in the scene
override HAS_PLANE: bool;              // which wall kinds the scene has
override HAS_CYLINDER: bool;
override HAS_PLATE: bool;
override OVERLAP_DEFINITION: u32;      // OVERLAP_PROJECTED or OVERLAP_DEEPEST_DISTANCE
override NEWTON_TOLERANCE: f32;        // deepest-point Newton stops at |dx| <= this * scale
override MAX_NEWTON_ITERATIONS: u32;
override SECULAR_TOLERANCE: f32;       // cold start: | |u| - 1 | accepted before the polish
override MAX_SECULAR_ITERATIONS: u32;
override MAX_OVERLAP_FRACTION: f32;    // cpu::MAX_OVERLAP_FRACTION: overlap sanity limit / min semi-axis
override ROLLING_REGULARISATION_CONTACTS: f32;  // contact::law::ROLLING_REGULARISATION_CONTACTS
override TEST_TRIG_ERROR: f32;         // test only, 0 in runs: error added to the rotation's sin/cos
