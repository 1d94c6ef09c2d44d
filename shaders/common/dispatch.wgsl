// Linear invocation index of a 1D or 2D dispatch: the host splits more than
// max_compute_workgroups_per_dimension workgroups over y (gpu::passes::workgroups).
fn linear_index(gid: vec3<u32>, num_workgroups: vec3<u32>) -> u32 {
    return gid.x + gid.y * num_workgroups.x * WORKGROUP_SIZE;
}
