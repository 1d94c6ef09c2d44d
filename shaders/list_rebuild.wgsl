// Neighbour-list rebuild decision (docs/ENGINES.md, "GPU neighbour skin"; the GPU twin of the skin
// check in cpu::CpuEngine::step). The lists are rebuilt when some particle moved more than
// SKIN_TRIGGER since the last build (kick_drift raises status.rebuild) or the host asks for it
// (a placement, a restored state, the first evaluation). One thread writes the indirect dispatch
// sizes of the build kernels (hash_count, the scan, hash_scatter, cell_sort, pair_search,
// list_alloc, list_link): the host's full sizes when a build is due, zero workgroups otherwise. The
// decision stays on the device: no read-back per step.
//
// rebuild_dispatch holds DISPATCH_SETS (x, y, z) workgroup counts twice: first the full sizes
// (written once by the host, gpu::list_rebuild::DispatchSet), then the live ones that the build
// kernels are dispatched with. It is bound only here (group 3), so that no dispatch binds it as
// storage while reading it as indirect arguments.

@group(3) @binding(0) var<storage, read_write> rebuild_dispatch: array<u32>;

const DISPATCH_SETS: u32 = 5u;

@compute @workgroup_size(1)
fn rebuild_decide() {
    var build = false;
    if !halted() {
        build = atomicExchange(&status.rebuild, 0u) != 0u || REBUILD_EVERY_STEP;
    }
    if build {
        atomicAdd(&status.builds, 1u);
        atomicStore(&status.records_used, 0u);
        atomicStore(&status.wall_slots_used, 0u);
    }
    for (var k = 0u; k < 3u * DISPATCH_SETS; k++) {
        rebuild_dispatch[3u * DISPATCH_SETS + k] = select(0u, rebuild_dispatch[k], build);
    }
}
