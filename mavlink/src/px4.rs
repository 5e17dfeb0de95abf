//! PX4's actuator conventions on the link (`hil.actuator_output`): what the numbers in
//! `HIL_ACTUATOR_CONTROLS.controls` mean, as pure functions.
//!
//! - `force_linear` (the default): `controls[i] = f_i / force_max`, rotors in the scenario's
//!   output order.
//! - `px4_normalized`: PX4's normalised motor commands `u_j` in [0, 1], motor `j + 1` of PX4's
//!   numbering of the airframe ([`igc::rotors::px4_motor_order`]), through PX4's thrust model
//!   (`THR_MDL_FAC`, `fac` in [0, 1]): the normalised thrust of a command is
//!   `t(u) = (1 - fac) u + fac u^2` and the rotor force `f = t(u) force_max`. The bridge sends
//!   `u = t^-1(f / force_max)`; a simulator whose thrust is quadratic in its command (rotor speed
//!   linear in `u`) is `fac = 1`.
//!
//! Bounds: normalised thrusts are clamped to [0, 1] before the inverse (a force beyond
//! `force_max` or below zero cannot be commanded), and commands to [0, 1] before the curve.

use igc::rotors::{px4_motor_order, MAX_ROTORS};
use igc::scenario::{ActuatorOutput, RotorSpec};

/// PX4's thrust model, `THR_MDL_FAC`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustCurve {
    factor: f64,
}

impl ThrustCurve {
    /// The curve of `factor`; an error outside [0, 1] (the scenario's rules refuse it first,
    /// naming `hil.thrust_model_factor`).
    pub fn new(factor: f64) -> Result<ThrustCurve, String> {
        if (0.0..=1.0).contains(&factor) {
            Ok(ThrustCurve { factor })
        } else {
            Err(format!("THR_MDL_FAC must be in [0, 1], got {factor}"))
        }
    }

    /// `THR_MDL_FAC`, in [0, 1].
    pub fn factor(&self) -> f64 {
        self.factor
    }

    /// Normalised thrust `t(u) = (1 - fac) u + fac u^2` of a command (clamped to [0, 1]).
    pub fn thrust(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        (1.0 - self.factor) * u + self.factor * u * u
    }

    /// The command of a normalised thrust (clamped to [0, 1]): the root in [0, 1] of
    /// `fac u^2 + (1 - fac) u - t = 0`, written as `2 t / ((1 - fac) + sqrt((1 - fac)^2 +
    /// 4 fac t))` so that `fac = 0` gives `u = t` exactly and no difference cancels.
    pub fn command(&self, t: f64) -> f64 {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let a = 1.0 - self.factor;
        let d = a + (a * a + 4.0 * self.factor * t).sqrt();
        if d > 0.0 {
            (2.0 * t / d).min(1.0)
        } else {
            0.0
        }
    }
}

/// Rotor forces to `HIL_ACTUATOR_CONTROLS.controls` and back, for one airframe and mode.
#[derive(Debug, Clone, PartialEq)]
pub struct ActuatorMap {
    /// How rotor forces become commands.
    pub output: ActuatorOutput,
    /// PX4's thrust curve (`THR_MDL_FAC`).
    pub curve: ThrustCurve,
    /// N per rotor at full command.
    pub force_max: f64,
    /// `order[j]`: the stack's rotor that control `j` drives.
    pub order: Vec<usize>,
}

impl ActuatorMap {
    /// The map of `[vehicle.rotors]` `rotors` under `output` with PX4's `THR_MDL_FAC`
    /// `factor` (used by `px4_normalized` only).
    pub fn new(
        output: ActuatorOutput,
        factor: f64,
        rotors: &RotorSpec,
    ) -> Result<ActuatorMap, String> {
        let order = px4_motor_order(rotors);
        let order = match output {
            ActuatorOutput::ForceLinear => (0..order.len()).collect(),
            ActuatorOutput::Px4Normalized => order,
        };
        Ok(ActuatorMap {
            output,
            curve: ThrustCurve::new(factor)?,
            force_max: rotors.force_max,
            order,
        })
    }

    /// Number of rotors (controls used).
    pub fn count(&self) -> usize {
        self.order.len()
    }

    /// The controls of rotor forces `forces` (N, the stack's order); controls past the rotor
    /// count are 0.
    pub fn controls(&self, forces: &[f64]) -> [f32; 16] {
        let mut controls = [0.0f32; 16];
        for (j, &i) in self.order.iter().enumerate().take(MAX_ROTORS) {
            let f = forces.get(i).copied().unwrap_or(0.0);
            controls[j] = match self.output {
                ActuatorOutput::ForceLinear => f / self.force_max,
                ActuatorOutput::Px4Normalized => self.curve.command(f / self.force_max),
            } as f32;
        }
        controls
    }

    /// Rotor forces (N, the stack's order) of controls: what the peer applies. The inverse of
    /// [`ActuatorMap::controls`] within the bounds (and float32).
    pub fn forces(&self, controls: &[f32]) -> Vec<f64> {
        let mut forces = vec![0.0; self.count()];
        for (j, &i) in self.order.iter().enumerate() {
            let u = controls.get(j).copied().unwrap_or(0.0) as f64;
            forces[i] = match self.output {
                ActuatorOutput::ForceLinear => u * self.force_max,
                ActuatorOutput::Px4Normalized => self.curve.thrust(u) * self.force_max,
            };
        }
        forces
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use igc::rotors::RotorModel;
    use igc::scenario::RotorPreset;
    use nalgebra::Vector3;

    fn spec(preset: Option<RotorPreset>, force_min: f64, force_max: f64) -> RotorSpec {
        RotorSpec {
            preset,
            arm_length: Some(0.17),
            yaw_moment_per_force: Some(0.016),
            force_min,
            force_max,
            ..RotorSpec::default()
        }
    }

    #[test]
    fn fac_0_is_linear_and_fac_1_quadratic() {
        let lin = ThrustCurve::new(0.0).unwrap();
        let quad = ThrustCurve::new(1.0).unwrap();
        for k in 0..=100 {
            let u = k as f64 / 100.0;
            assert_eq!(lin.thrust(u), u);
            assert_eq!(lin.command(u), u, "fac = 0 inverts exactly");
            assert!((quad.thrust(u) - u * u).abs() < 1e-15);
            assert!((quad.command(u * u) - u).abs() < 1e-12, "{u}");
            assert!((quad.command(u) - u.sqrt()).abs() < 1e-12, "{u}");
        }
        // PX4's documented middle: fac 0.5 at half command gives 0.375 of full thrust.
        let half = ThrustCurve::new(0.5).unwrap();
        assert!((half.thrust(0.5) - 0.375).abs() < 1e-15);
        assert!((half.command(0.375) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_curve_round_trips_and_clamps_its_bounds() {
        for fac in [0.0, 0.1, 0.3, 0.5, 0.9, 1.0] {
            let c = ThrustCurve::new(fac).unwrap();
            for k in 0..=1000 {
                let t = k as f64 / 1000.0;
                let u = c.command(t);
                assert!((0.0..=1.0).contains(&u));
                assert!((c.thrust(u) - t).abs() < 1e-12, "fac {fac} t {t}");
            }
            assert_eq!(c.command(1.5), 1.0);
            assert_eq!(c.command(-0.5), 0.0);
            assert_eq!(c.command(f64::NAN), 0.0);
            assert_eq!(c.thrust(2.0), 1.0);
            assert_eq!(c.thrust(-1.0), 0.0);
        }
    }

    #[test]
    fn a_factor_outside_0_1_is_refused() {
        for fac in [-0.01, 1.01, f64::NAN, f64::INFINITY] {
            let e = ThrustCurve::new(fac).unwrap_err();
            assert!(e.contains("THR_MDL_FAC"), "{e}");
        }
    }

    /// Force -> u -> force round trips against the allocation: the peer's forces of the
    /// bridge's controls make the wrench the allocator asked for, to float32.
    #[test]
    fn mapping_round_trips_against_the_allocation() {
        let mut seed = 7u64;
        let mut r = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for preset in [
            None,
            Some(RotorPreset::QuadX),
            Some(RotorPreset::QuadPlus),
            Some(RotorPreset::HexX),
        ] {
            let s = spec(preset, 0.2, 5.0);
            let model = RotorModel::from_spec(&s);
            for (output, fac) in [
                (ActuatorOutput::ForceLinear, 0.0),
                (ActuatorOutput::Px4Normalized, 0.0),
                (ActuatorOutput::Px4Normalized, 0.4),
                (ActuatorOutput::Px4Normalized, 1.0),
            ] {
                let map = ActuatorMap::new(output, fac, &s).unwrap();
                assert_eq!(map.count(), model.count());
                for _ in 0..200 {
                    let thrust = model.count() as f64 * (0.5 + 3.0 * r());
                    let torque = Vector3::new(r() - 0.5, r() - 0.5, 0.1 * (r() - 0.5));
                    let a = model.mix_saturated(thrust, &torque);
                    let controls = map.controls(&a.forces[..model.count()]);
                    assert!(controls[model.count()..].iter().all(|&u| u == 0.0));
                    assert!(controls.iter().all(|&u| (0.0..=1.0).contains(&u)));
                    let back = map.forces(&controls);
                    let mut f = [0.0; MAX_ROTORS];
                    f[..back.len()].copy_from_slice(&back);
                    for (x, y) in f.iter().zip(&a.forces) {
                        // float32 commands: 6e-8 relative, the quadratic's slope at most 2.
                        assert!((x - y).abs() <= 3e-7 * 5.0, "{output:?} {fac}: {x} {y}");
                    }
                    let (t0, tau0) = model.wrench(&a.forces);
                    let (t1, tau1) = model.wrench(&f);
                    assert!((t0 - t1).abs() <= 1e-5, "{t0} {t1}");
                    assert!((tau0 - tau1).norm() <= 1e-6, "{tau0} {tau1}");
                }
            }
        }
    }

    #[test]
    fn px4_normalized_reorders_the_paper_layout_only() {
        let s = spec(None, 0.0, 4.0);
        let map = ActuatorMap::new(ActuatorOutput::Px4Normalized, 0.0, &s).unwrap();
        // Stack 1 front, 2 left, 3 rear, 4 right -> PX4 1 right, 2 left, 3 front, 4 rear.
        let c = map.controls(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(&c[..4], &[1.0, 0.5, 0.25, 0.75]);
        let lin = ActuatorMap::new(ActuatorOutput::ForceLinear, 0.0, &s).unwrap();
        assert_eq!(
            &lin.controls(&[1.0, 2.0, 3.0, 4.0])[..4],
            &[0.25, 0.5, 0.75, 1.0]
        );
        let x = spec(Some(RotorPreset::QuadX), 0.0, 4.0);
        let map = ActuatorMap::new(ActuatorOutput::Px4Normalized, 0.0, &x).unwrap();
        assert_eq!(
            &map.controls(&[1.0, 2.0, 3.0, 4.0])[..4],
            &[0.25, 0.5, 0.75, 1.0]
        );
        // Quadratic: a quarter of full thrust is half command.
        let map = ActuatorMap::new(ActuatorOutput::Px4Normalized, 1.0, &x).unwrap();
        assert_eq!(map.controls(&[1.0])[0], 0.5);
        // Beyond the rotor's range: clamped.
        assert_eq!(map.controls(&[9.0, -1.0])[..2], [1.0, 0.0]);
    }
}
