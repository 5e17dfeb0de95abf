use super::saturation_bits as bits;
use super::*;
use crate::spec::{RotorGeometrySpec, RotorPreset, RotorSpec};
use crate::testing::uniform;
use approx::assert_relative_eq;
use nalgebra::{Matrix4, SMatrix, Vector3, Vector4};

const L: f64 = 0.25;
const K: f64 = 0.016;

fn model(preset: RotorPreset, force_min: f64, force_max: f64) -> RotorModel {
    RotorModel::from_spec(&RotorSpec {
        preset: Some(preset),
        arm_length: Some(L),
        yaw_moment_per_force: Some(K),
        force_min,
        force_max,
        ..RotorSpec::default()
    })
}

fn forces(f: &[f64]) -> RotorForces {
    let mut out = [0.0; MAX_ROTORS];
    out[..f.len()].copy_from_slice(f);
    out
}

/// The allocation's first `n` columns, row by row.
fn rows(m: &RotorModel) -> Vec<Vec<f64>> {
    (0..4)
        .map(|r| (0..m.count()).map(|c| m.allocation[(r, c)]).collect())
        .collect()
}

/// Eq. 2 as the stack wrote it before the geometry was data (FLU; rotors at +x, +y, -x, -y).
#[rustfmt::skip]
fn eq_2() -> Matrix4<f64> {
    Matrix4::new(
        1.0, 1.0, 1.0, 1.0,
        0.0, L, 0.0, -L,
        -L, 0.0, L, 0.0,
        K, -K, K, -K,
    )
}

#[test]
fn quad_plus_is_eq_2_bit_for_bit_and_so_are_its_mixer_and_products() {
    let m = model(RotorPreset::QuadPlus, -1e9, 1e9);
    let old = eq_2();
    let old_inv = old.try_inverse().unwrap();
    for r in 0..4 {
        for c in 0..4 {
            assert_eq!(
                m.allocation[(r, c)].to_bits(),
                old[(r, c)].to_bits(),
                "({r}, {c})"
            );
            assert_eq!(
                m.mixer[(c, r)].to_bits(),
                old_inv[(c, r)].to_bits(),
                "({c}, {r})"
            );
        }
    }
    // A file without `preset` (the format before the presets) is this layout.
    let legacy = RotorModel::from_spec(&RotorSpec {
        arm_length: Some(L),
        yaw_moment_per_force: Some(K),
        force_min: -1e9,
        force_max: 1e9,
        ..RotorSpec::default()
    });
    assert_eq!(legacy, m);
    let mut u = uniform();
    for _ in 0..1000 {
        let w = Vector4::new(10.0 * u(), u(), u(), 0.1 * u());
        let f = m.mix(w[0], &Vector3::new(w[1], w[2], w[3]));
        let f_old = old_inv * w;
        for i in 0..4 {
            assert_eq!(f[i].to_bits(), f_old[i].to_bits());
        }
        assert_eq!(
            m.mix_saturated(w[0], &Vector3::new(w[1], w[2], w[3]))
                .forces,
            f
        );
        let (t, tau) = m.wrench(&f);
        let w_old = old * Vector4::new(f[0], f[1], f[2], f[3]);
        assert_eq!(t.to_bits(), w_old[0].to_bits());
        for i in 0..3 {
            assert_eq!(tau[i].to_bits(), w_old[i + 1].to_bits());
        }
    }
}

#[test]
fn quad_x_allocation_is_the_hand_computed_one() {
    // FLU positions (PX4's FRD with y flipped): 1 (a, -a), 2 (-a, a), 3 (a, a), 4 (-a, -a);
    // roll = y, pitch = -x, yaw = -KM with KM = +k for the CCW rotors 1 and 2.
    let m = model(RotorPreset::QuadX, 0.0, 6.0);
    let a = L / 2f64.sqrt();
    let expected = [
        [1.0, 1.0, 1.0, 1.0],
        [-a, a, a, -a],
        [-a, a, -a, a],
        [-K, -K, K, K],
    ];
    for (r, row) in rows(&m).iter().enumerate() {
        for (c, x) in row.iter().enumerate() {
            assert_relative_eq!(*x, expected[r][c], epsilon = 1e-15);
        }
    }
    // Physics, written out: the left rotors (2, 3) roll the body right side down (+x), the rear
    // ones (2, 4) pitch it nose down (+y), the CW ones (3, 4) yaw it counter-clockwise (+z).
    let (_, tau) = m.wrench(&forces(&[0.0, 1.0, 1.0, 0.0]));
    assert!(tau.x > 0.0 && tau.y.abs() < 1e-15 && tau.z.abs() < 1e-15);
    let (_, tau) = m.wrench(&forces(&[0.0, 1.0, 0.0, 1.0]));
    assert!(tau.y > 0.0 && tau.x.abs() < 1e-15);
    let (_, tau) = m.wrench(&forces(&[0.0, 0.0, 1.0, 1.0]));
    assert!(tau.z > 0.0 && tau.x.abs() < 1e-15 && tau.y.abs() < 1e-15);
}

#[test]
fn hex_x_allocation_is_the_hand_computed_one() {
    // FLU positions: 1 (0, -l), 2 (0, l), 3 (c l, l/2), 4 (-c l, -l/2), 5 (c l, -l/2),
    // 6 (-c l, l/2); spins CW, CCW, CW, CCW, CCW, CW.
    let m = model(RotorPreset::HexX, 0.0, 6.0);
    let c = 3f64.sqrt() / 2.0 * L;
    let h = L / 2.0;
    let expected = [
        [1.0; 6],
        [-L, L, h, -h, -h, h],
        [0.0, 0.0, -c, c, -c, c],
        [K, -K, K, -K, -K, K],
    ];
    assert_eq!(m.count(), 6);
    for (r, row) in rows(&m).iter().enumerate() {
        for (col, x) in row.iter().enumerate() {
            assert_relative_eq!(*x, expected[r][col], epsilon = 1e-15);
        }
    }
    // Least squares across six rotors: hover thrust is shared equally.
    let f = m.mix(6.0, &Vector3::zeros());
    for x in &f[..6] {
        assert_relative_eq!(*x, 1.0, epsilon = 1e-12);
    }
    assert_eq!(&f[6..], &[0.0, 0.0]);
}

#[test]
fn px4_rotor_parameters_build_the_preset_they_describe() {
    // CA_ROTORn_PX/PY/KM of a quad X with 0.25 m arms, PX4's order, as a PX4 user writes them.
    let a = L / 2f64.sqrt();
    let rotor = |px: f64, py: f64, km: f64| RotorGeometrySpec {
        position_frd: [px, py, 0.0],
        axis_frd: [0.0, 0.0, -1.0],
        km,
    };
    let explicit = RotorModel::from_spec(&RotorSpec {
        rotors: vec![
            rotor(a, a, K),
            rotor(-a, -a, K),
            rotor(a, -a, -K),
            rotor(-a, a, -K),
        ],
        force_max: 6.0,
        ..RotorSpec::default()
    });
    let preset = model(RotorPreset::QuadX, 0.0, 6.0);
    assert_relative_eq!(explicit.allocation, preset.allocation, epsilon = 1e-15);
    assert_relative_eq!(explicit.mixer, preset.mixer, epsilon = 1e-12);
}

#[test]
fn the_mixer_inverts_the_allocation_away_from_saturation() {
    let mut u = uniform();
    for preset in [RotorPreset::QuadX, RotorPreset::QuadPlus, RotorPreset::HexX] {
        let m = model(preset, 0.0, 6.0);
        assert_eq!(m.independent_axes(), 4, "{preset:?}");
        for _ in 0..200 {
            // Around hover (7 N) with torques small enough for every rotor to stay in 0..6 N.
            let thrust = 7.0 + u();
            let torque = Vector3::new(0.1 * u(), 0.1 * u(), 0.01 * u());
            let a = m.mix_saturated(thrust, &torque);
            assert_eq!(a.saturation, 0, "{preset:?}: {a:?}");
            assert_eq!(a.forces, m.mix(thrust, &torque));
            let (t, tau) = m.wrench(&a.forces);
            assert_relative_eq!(t, thrust, epsilon = 1e-12);
            assert_relative_eq!(tau, torque, epsilon = 1e-12);
        }
        // And the allocation of the mix of any forces in the mixer's range gives them back.
        let m_b: SMatrix<f64, 4, 4> = m.allocation * m.mixer;
        assert_relative_eq!(m_b, Matrix4::identity(), epsilon = 1e-12);
    }
}

/// Every rotor within the limits.
fn within(m: &RotorModel, a: &Allocated) -> bool {
    a.forces[..m.count()]
        .iter()
        .all(|f| (m.force_min..=m.force_max).contains(f))
}

#[test]
fn yaw_is_given_up_first_thrust_and_roll_pitch_are_kept() {
    for preset in [RotorPreset::QuadX, RotorPreset::QuadPlus, RotorPreset::HexX] {
        let m = model(preset, 0.0, 6.0);
        // Hover thrust, some roll and pitch, and far more yaw than the rotors can give.
        let (thrust, torque) = (7.0, Vector3::new(0.05, -0.04, 0.5));
        assert!(!m.within_limits(&m.mix(thrust, &torque)));
        let a = m.mix_saturated(thrust, &torque);
        assert_eq!(a.saturation, bits::YAW, "{preset:?}: {a:?}");
        assert!(within(&m, &a), "{a:?}");
        let (t, tau) = m.wrench(&a.forces);
        assert_relative_eq!(t, thrust, epsilon = 1e-12);
        assert_relative_eq!(tau.x, torque.x, epsilon = 1e-12);
        assert_relative_eq!(tau.y, torque.y, epsilon = 1e-12);
        // Yaw is reduced, not reversed, and as much of it is kept as the rotors allow: a rotor
        // is on a limit.
        assert!(tau.z > 0.0 && tau.z < torque.z, "{preset:?}: yaw {}", tau.z);
        assert!(a.forces[..m.count()].iter().any(|&f| f.abs() < 1e-12));
    }
}

#[test]
fn at_full_thrust_thrust_comes_down_before_roll_and_pitch() {
    let m = model(RotorPreset::QuadX, 0.0, 6.0);
    // 23 N of the 24 N the rotors have, with a roll torque that needs 1.1 N more on one side.
    let (thrust, torque) = (23.0, Vector3::new(0.4, 0.0, 0.0));
    let a = m.mix_saturated(thrust, &torque);
    assert_eq!(a.saturation, bits::THRUST, "{a:?}");
    assert!(within(&m, &a));
    let (t, tau) = m.wrench(&a.forces);
    assert!(t < thrust - 0.5, "thrust {t}");
    assert_relative_eq!(tau, torque, epsilon = 1e-12);
}

#[test]
fn roll_and_pitch_are_cut_only_when_thrust_cannot_make_room() {
    let m = model(RotorPreset::QuadX, 0.0, 6.0);
    // More roll than the rotors can make at any thrust (6 N on one side, 0 on the other
    // gives 2 * 6 * l / sqrt 2 = 2.12 N m).
    let (thrust, torque) = (7.0, Vector3::new(5.0, 0.0, 0.0));
    let a = m.mix_saturated(thrust, &torque);
    assert!(a.saturation & bits::ROLL_PITCH != 0, "{a:?}");
    assert!(within(&m, &a));
    let (_, tau) = m.wrench(&a.forces);
    assert!(tau.x > 1.0 && tau.x < torque.x, "roll {}", tau.x);
    assert!(tau.y.abs() < 1e-12 && tau.z.abs() < 1e-12, "{tau}");
}

#[test]
fn thrust_below_the_minimum_is_clipped_not_raised_by_the_allocator() {
    let m = model(RotorPreset::QuadPlus, 0.5, 6.0);
    let a = m.mix_saturated(0.0, &Vector3::zeros());
    assert_eq!(a.saturation, bits::CLIPPED, "{a:?}");
    assert_eq!(&a.forces[..4], &[0.5; 4]);
}

#[test]
fn a_tilted_rotor_pushes_sideways_and_an_upright_set_does_not() {
    let upright = model(RotorPreset::QuadX, 0.0, 6.0);
    assert_eq!(upright.lateral_force(&forces(&[1.0; 4])), None);
    // Rotor 1 tilted 10 degrees towards +y FRD (to the right): it pushes the body to -y FLU.
    let tilt = 10f64.to_radians();
    let positions_frd = [[L, 0.0, 0.0], [0.0, -L, 0.0], [-L, 0.0, 0.0], [0.0, L, 0.0]];
    let rotors = positions_frd
        .iter()
        .enumerate()
        .map(|(i, &position_frd)| RotorGeometrySpec {
            position_frd,
            axis_frd: if i == 0 {
                [0.0, tilt.sin(), -tilt.cos()]
            } else {
                [0.0, 0.0, -1.0]
            },
            km: if i % 2 == 0 { -K } else { K },
        })
        .collect();
    let m = RotorModel::from_spec(&RotorSpec {
        rotors,
        force_max: 6.0,
        ..RotorSpec::default()
    });
    let side = m.lateral_force(&forces(&[2.0, 0.0, 0.0, 0.0])).unwrap();
    assert_relative_eq!(
        side,
        Vector3::new(0.0, -2.0 * tilt.sin(), 0.0),
        epsilon = 1e-12
    );
    let (t, _) = m.wrench(&forces(&[2.0, 0.0, 0.0, 0.0]));
    assert_relative_eq!(t, 2.0 * tilt.cos(), epsilon = 1e-12);
}

#[test]
fn rotors_on_one_line_cannot_make_four_independent_axes() {
    let rotors = (0..4)
        .map(|i| RotorGeometrySpec {
            position_frd: [0.1 * i as f64, 0.0, 0.0],
            axis_frd: [0.0, 0.0, -1.0],
            km: K,
        })
        .collect();
    let m = RotorModel::from_spec(&RotorSpec {
        rotors,
        force_max: 6.0,
        ..RotorSpec::default()
    });
    assert!(m.independent_axes() < 4);
}

#[test]
fn px4_motor_order_puts_each_motor_where_px4_numbers_it() {
    let spec = |preset: Option<RotorPreset>| RotorSpec {
        preset,
        arm_length: Some(L),
        yaw_moment_per_force: Some(K),
        force_max: 5.0,
        ..RotorSpec::default()
    };
    assert_eq!(
        px4_motor_order(&spec(Some(RotorPreset::QuadX))),
        [0, 1, 2, 3]
    );
    assert_eq!(
        px4_motor_order(&spec(Some(RotorPreset::HexX))),
        [0, 1, 2, 3, 4, 5]
    );
    // The paper's + (1 front, 2 left, 3 rear, 4 right) in PX4's Quadrotor + order (1 right,
    // 2 left, 3 front, 4 rear): checked on the geometry itself, FLU (right is -y).
    for preset in [None, Some(RotorPreset::QuadPlus)] {
        let s = spec(preset);
        let order = px4_motor_order(&s);
        let g = Geometry::from_spec(&s);
        let at = |j: usize| g.rotors[order[j]].position_body / L;
        assert_relative_eq!(at(0), Vector3::new(0.0, -1.0, 0.0));
        assert_relative_eq!(at(1), Vector3::new(0.0, 1.0, 0.0));
        assert_relative_eq!(at(2), Vector3::new(1.0, 0.0, 0.0));
        assert_relative_eq!(at(3), Vector3::new(-1.0, 0.0, 0.0));
        // PX4: 1 and 2 counter-clockwise (KM > 0), 3 and 4 clockwise.
        let km: Vec<f64> = (0..4).map(|j| g.rotors[order[j]].km.signum()).collect();
        assert_eq!(km, [1.0, 1.0, -1.0, -1.0]);
    }
    // Rotor tables are in CA_ROTORn order already.
    let tables = RotorSpec {
        rotors: (0..5)
            .map(|i| RotorGeometrySpec {
                position_frd: [i as f64, 1.0, 0.0],
                axis_frd: [0.0, 0.0, -1.0],
                km: 0.01,
            })
            .collect(),
        force_max: 5.0,
        ..RotorSpec::default()
    };
    assert_eq!(px4_motor_order(&tables), [0, 1, 2, 3, 4]);
}
