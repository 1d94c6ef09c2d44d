// The precision self-test (src/gpu/precision.rs runs it once per device, docs/ENGINES.md "GPU
// precision"): the engine's own anchored-position functions (anchor.wgsl) and its finiteness
// test (quat.wgsl), on inputs read from a buffer so that nothing can be folded at compile time.
// A compiler that reassociates these expressions, or assumes values finite, fails it.
// Textbook probes such as (a + b) - a or inf - inf are no use here: lavapipe turns those
// patterns into b and 0 (most likely Mesa's NIR algebraic rewrites), yet its engine tests all
// pass, because the engine's expressions avoid them.

@group(0) @binding(0) var<storage, read> probe_inputs: array<u32, 16>;
@group(0) @binding(1) var<storage, read_write> probe_outputs: array<u32, 4>;

fn input_f32(k: u32) -> f32 {
    return bitcast<f32>(probe_inputs[k]);
}

fn input_i32(k: u32) -> i32 {
    return bitcast<i32>(probe_inputs[k]);
}

@compute @workgroup_size(1)
fn precision_probe() {
    // What qvec_value rounds away, recovered exactly (inputs 0-1: quanta and remainder).
    let scalar = QVec(vec3<i32>(input_i32(0)), vec3<f32>(input_f32(1)));
    probe_outputs[0] = bitcast<u32>(qvec_rounding(scalar).x);
    // The precise length of an anchored separation (inputs 2-7: quanta, then remainders).
    let separation = QVec(
        vec3<i32>(input_i32(2), input_i32(3), input_i32(4)),
        vec3<f32>(input_f32(5), input_f32(6), input_f32(7)),
    );
    let length = precise_length(separation);
    probe_outputs[1] = bitcast<u32>(length.quanta);
    probe_outputs[2] = bitcast<u32>(length.rem);
    // A drift of kick_drift's form (half kick by f/m, then offset + dt v; written out here, as
    // kick_drift has no function of its own for it) with an infinite and with a NaN force
    // (inputs 8-13: offset, dt, velocity, inverse mass, then +inf and a NaN): both must be seen.
    let offset = input_f32(8);
    let dt = input_f32(9);
    let velocity = input_f32(10);
    let inverse_mass = input_f32(11);
    let infinite = offset + dt * (velocity + 0.5 * dt * (input_f32(12) * inverse_mass));
    let not_a_number = offset + dt * (velocity + 0.5 * dt * (input_f32(13) * inverse_mass));
    probe_outputs[3] = select(0u, 1u, is_finite_f32(infinite)) | select(0u, 2u, is_finite_f32(not_a_number));
}
