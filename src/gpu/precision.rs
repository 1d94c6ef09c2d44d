//! The precision self-test, run once when a device is created (`shaders/precision.wgsl`,
//! docs/ENGINES.md "GPU precision"): the engine's own anchored-position functions must come
//! out exact, and a drift with an infinite or NaN force must fail its finiteness test. An
//! adapter whose compiler reorders that arithmetic or assumes finite values (fast math)
//! would lose about six digits of every anchored position and silence the instability
//! reports, so it is refused with what the probe saw. Metal is refused before the probe:
//! wgpu 30 compiles its shaders with Apple's default options, fast math on, and offers no
//! way to turn it off, and a probe of a few functions cannot prove the rest safe.

use super::buffers::{read_pod, storage};
use super::device::GpuContext;
use super::pipelines::compile_compute;
use super::shaders::{ANCHOR_WGSL, QUAT_WGSL};
use crate::error::{Error, Result};

const PRECISION_WGSL: &str = include_str!("../../shaders/precision.wgsl");

/// The probe's quantum, 2^-13 m (the engine's for 0.3 mm to 0.6 mm bounding diameters; any
/// power of two tests the same arithmetic).
const QUANTUM: f64 = 1.0 / 8192.0;

/// The probe's inputs (f32 and i32 as bit patterns): an anchored scalar, an anchored
/// separation of about 0.28 m, and a drift with an infinite and a NaN force.
pub fn probe_inputs() -> [u32; 16] {
    let f = |x: f32| x.to_bits();
    let i = |k: i32| k as u32;
    [
        i(12_345),
        f(2.3e-5),
        i(1_000),
        i(-2_000),
        i(500),
        f(1.1e-5),
        f(-2.7e-5),
        f(3.3e-5),
        f(1e-3),
        f(1e-5),
        f(0.2),
        f(1e3),
        f32::INFINITY.to_bits(),
        f32::NAN.to_bits(),
        0,
        0,
    ]
}

/// What the probe wrote, in the order of `shaders/precision.wgsl`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProbeOutputs(pub [u32; 4]);

impl ProbeOutputs {
    /// `Ok` when the engine's arithmetic came out as IEEE f32 in the order written gives
    /// it, else what failed and what it means for the engine. The expectations are exact
    /// values in f64, not an emulation of the kernel.
    pub fn verdict(&self) -> std::result::Result<(), String> {
        let input = probe_inputs();
        let [rounding, quanta, rem, finite] = self.0;
        let mut failed = Vec::new();
        // qvec_rounding: (k Q + r) minus its nearest f32, which f64 holds exactly.
        let (k, r) = (input[0] as i32, f32::from_bits(input[1]));
        let value = k as f64 * QUANTUM + r as f64;
        let exact = value - value as f32 as f64;
        if f32::from_bits(rounding) as f64 != exact {
            failed.push(format!(
                "qvec_rounding gave {:e}, not the exact {exact:e}: the compiler reorders the \
                 anchored-position arithmetic",
                f32::from_bits(rounding)
            ));
        }
        // precise_length: within 1e-6 quanta of the true length (its design keeps 1e-7).
        let axis =
            |n: usize| (input[2 + n] as i32) as f64 * QUANTUM + f32::from_bits(input[5 + n]) as f64;
        let length = (axis(0).powi(2) + axis(1).powi(2) + axis(2).powi(2)).sqrt();
        let got = (quanta as i32) as f64 * QUANTUM + f32::from_bits(rem) as f64;
        if !((got - length).abs() <= 1e-6 * QUANTUM) {
            failed.push(format!(
                "precise_length is off by {:.2e} quanta (at most 1e-6 allowed): the compiler \
                 reorders or contracts the anchored-position arithmetic",
                (got - length) / QUANTUM
            ));
        }
        if finite != 0 {
            failed.push(format!(
                "a drift with an infinite or NaN force was taken for finite (flags {finite}): \
                 the compiler assumes finite values, which would silence the instability reports"
            ));
        }
        if failed.is_empty() {
            Ok(())
        } else {
            Err(failed.join("; "))
        }
    }
}

/// Runs the probe on `context`'s device and returns what it wrote.
pub fn run_probe(context: &GpuContext) -> Result<ProbeOutputs> {
    let device = &context.device;
    let source = format!("override QUANTUM: f32;\n{QUAT_WGSL}\n{ANCHOR_WGSL}\n{PRECISION_WGSL}");
    let pipeline = compile_compute(
        device,
        "precision_probe",
        source,
        None,
        &[("QUANTUM", QUANTUM)],
    )?;
    let inputs = storage(device, "precision probe inputs", 64);
    context
        .queue
        .write_buffer(&inputs, 0, bytemuck::cast_slice(&probe_inputs()));
    let outputs = storage(device, "precision probe outputs", 16);
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("precision probe"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: inputs.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 1,
                resource: outputs.as_entire_binding(),
            },
        ],
    });
    super::passes::submit_one_dispatch(context, "precision probe", &pipeline, &bind, (1, 1));
    let words: Vec<u32> = read_pod(context, &outputs, 4, None)?;
    Ok(ProbeOutputs([words[0], words[1], words[2], words[3]]))
}

/// Refuses an adapter that cannot run the engine's f32 arithmetic as written: Metal (fast
/// math that wgpu 30 cannot turn off), or any whose probe fails.
pub fn check_adapter(context: &GpuContext) -> Result<()> {
    let info = &context.info;
    if info.backend == wgpu::Backend::Metal {
        return Err(Error::Gpu(format!(
            "{} (Metal) is refused: wgpu 30 compiles Metal shaders with fast math on and offers \
             no way to turn it off, and the engine's anchored positions need f32 arithmetic in \
             the order written; use --backend cpu",
            info.name
        )));
    }
    run_probe(context)?.verdict().map_err(|why| {
        Error::Gpu(format!(
            "{} ({:?}) fails the precision self-test: {why}; use another adapter or --backend cpu",
            info.name, info.backend
        ))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The verdict accepts what IEEE f32 in the written order gives (computed here on the
    /// host, the kernel's expressions in Rust) and names each kind of failure.
    #[test]
    fn verdict_accepts_ieee_and_names_each_failure() {
        let input = probe_inputs();
        let q = QUANTUM as f32;
        let (k, r) = (input[0] as i32, f32::from_bits(input[1]));
        let rounded = k as f32 * q + r;
        let whole = (rounded / q).round_ties_even();
        let rounding = (k - whole as i32) as f32 * q + (r - (rounded - whole * q));
        let axis =
            |n: usize| (input[2 + n] as i32) as f64 * QUANTUM + f32::from_bits(input[5 + n]) as f64;
        let length = (axis(0).powi(2) + axis(1).powi(2) + axis(2).powi(2)).sqrt();
        let quanta = (length / QUANTUM).round();
        let rem = (length - quanta * QUANTUM) as f32;
        let ieee = ProbeOutputs([rounding.to_bits(), quanta as i32 as u32, rem.to_bits(), 0]);
        assert_eq!(ieee.verdict(), Ok(()));
        let mut reordered = ieee;
        reordered.0[0] = 0;
        assert!(reordered.verdict().unwrap_err().contains("qvec_rounding"));
        let mut short = ieee;
        short.0[2] = (rem + 1e-9).to_bits();
        assert!(short.verdict().unwrap_err().contains("precise_length"));
        let mut finite_only = ieee;
        finite_only.0[3] = 3;
        assert!(finite_only
            .verdict()
            .unwrap_err()
            .contains("assumes finite"));
    }
}
