// The contact geometry of independent cases (`ellipdem contact FILE.json --backend gpu`, and the
// geometry cross-checks of tests/gpu_kernels.rs) through the same functions the engine kernels
// call. Own bindings: mirrors gpu::probe::PROBE_BINDINGS.

@group(0) @binding(0) var<storage, read> probe_cases: array<ProbeCase>;
@group(0) @binding(1) var<storage, read_write> probe_results: array<ContactGeom>;

@compute @workgroup_size(WORKGROUP_SIZE)
fn contact_probe(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let c = linear_index(gid, nwg);
    if c >= arrayLength(&probe_cases) {
        return;
    }
    let pc = probe_cases[c];
    let rot_i = quat_to_mat3(pc.pose_i.orientation);
    var g = contact_none(0u, true);
    if pc.kind == PROBE_PAIR {
        let separation = qvec_difference(pc.pose_i.anchor.xyz, pc.pose_i.offset.xyz, pc.pose_j.anchor.xyz, pc.pose_j.offset.xyz);
        g = pair_geometry(pc.body_i, rot_i, pc.body_j, quat_to_mat3(pc.pose_j.orientation), separation,
            vec3<f32>(0.0), vec3<f32>(0.0), false).geom;
    } else {
        let wall = pc.wall;
        let direction = wall.direction.xyz;
        let to_centre = qvec_difference(wall.anchor.xyz, wall.anchor_rem.xyz, pc.pose_i.anchor.xyz, pc.pose_i.offset.xyz);
        if pc.kind == PROBE_PLANE {
            g = plane_geometry(pc.body_i, rot_i, qvec_along(to_centre, direction, wall.aligned_axis), direction);
        } else if pc.kind == PROBE_CYLINDER {
            let radial = qvec_perpendicular(to_centre, direction, wall.aligned_axis);
            g = cylinder_geometry(pc.body_i, rot_i, precise_length(radial), radial_direction(radial, direction),
                direction, QScalar(wall.radius_quanta, wall.radius_rem), wall.radius, vec3<f32>(0.0)).geom;
        }
    }
    probe_results[c] = g;
}
