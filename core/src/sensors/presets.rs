//! Sensor parameters and the presets of real parts, from their datasheets (docs/src/estimator.md,
//! "Sensor presets"). A datasheet's tolerance (a "max" offset) is taken as 3 sigma; a CEP
//! (circular error probable, 50 % within) as `1.1774 sigma` per axis of a circular Gaussian;
//! discrete noise is the density times `sqrt(rate)`.

use crate::spec::{
    BaroPreset, BaroSpec, GnssPreset, GnssSpec, ImuPreset, ImuSpec, MagPreset, MagSpec,
    MocapPreset, MocapSpec, SensorsSpec,
};
use nalgebra::Vector3;

/// rad per degree.
const DEG: f64 = std::f64::consts::PI / 180.0;
/// m/s^2 per g (the datasheets' g).
const G0: f64 = 9.80665;
/// A CEP is this many sigma of each axis of a circular Gaussian (`sqrt(2 ln 2)`).
const CEP_PER_SIGMA: f64 = 1.177_410_022_515_474_6;

/// An IMU: gyro and accelerometer, both in the body frame (FLU), sampled together.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuParams {
    /// Hz
    pub rate_hz: f64,
    /// rad/s/sqrt(Hz)
    pub gyro_noise_density: f64,
    /// Turn-on bias, 1-sigma per axis, rad/s.
    pub gyro_bias_sigma: f64,
    /// rad/s^2/sqrt(Hz)
    pub gyro_bias_random_walk: f64,
    /// m/s^2/sqrt(Hz)
    pub accel_noise_density: f64,
    /// Turn-on bias, 1-sigma per axis, m/s^2.
    pub accel_bias_sigma: f64,
    /// m/s^3/sqrt(Hz)
    pub accel_bias_random_walk: f64,
}

impl ImuParams {
    /// TDK InvenSense ICM-42688-P (datasheet DS-000347 rev 1.6): gyro rate noise density
    /// 0.0028 deg/s/sqrt(Hz), gyro zero-rate offset +-0.5 deg/s (taken as 3 sigma after the
    /// board's calibration); accelerometer noise density 70 ug/sqrt(Hz), zero-g offset +-20 mg
    /// (3 sigma). The datasheet gives no bias instability: the random walks are PX4 EKF2's
    /// process noise defaults (`EKF2_GYR_B_NOISE` 1e-3 rad/s^2, `EKF2_ACC_B_NOISE` 3e-3 m/s^3)
    /// over a hundred, a part's drift over a flight of minutes. Sampled at 1 kHz (PX4's IMU rate).
    pub const ICM_42688_P: ImuParams = ImuParams {
        rate_hz: 1000.0,
        gyro_noise_density: 0.0028 * DEG,
        gyro_bias_sigma: 0.5 / 3.0 * DEG,
        gyro_bias_random_walk: 1e-5,
        accel_noise_density: 70e-6 * G0,
        accel_bias_sigma: 0.020 / 3.0 * G0,
        accel_bias_random_walk: 3e-5,
    };

    /// Bosch BMI088 (datasheet BST-BMI088-DS001 rev 1.9): gyro noise density 0.014 deg/s/sqrt(Hz),
    /// zero-rate offset +-1 deg/s; accelerometer noise density 175 ug/sqrt(Hz) (typical), zero-g offset +-20 mg; both tolerances taken as 3 sigma; random
    /// walks as [`ImuParams::ICM_42688_P`].
    pub const BMI088: ImuParams = ImuParams {
        rate_hz: 1000.0,
        gyro_noise_density: 0.014 * DEG,
        gyro_bias_sigma: 1.0 / 3.0 * DEG,
        gyro_bias_random_walk: 1e-5,
        accel_noise_density: 175e-6 * G0,
        accel_bias_sigma: 0.020 / 3.0 * G0,
        accel_bias_random_walk: 3e-5,
    };

    /// The truth, at 1 kHz.
    pub const IDEAL: ImuParams = ImuParams {
        rate_hz: 1000.0,
        gyro_noise_density: 0.0,
        gyro_bias_sigma: 0.0,
        gyro_bias_random_walk: 0.0,
        accel_noise_density: 0.0,
        accel_bias_sigma: 0.0,
        accel_bias_random_walk: 0.0,
    };
}

/// A GNSS receiver: position and velocity (world frame), late by `delay_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssParams {
    /// Hz
    pub rate_hz: f64,
    /// s
    pub delay_s: f64,
    /// 1-sigma per horizontal axis, m.
    pub horizontal_sigma: f64,
    /// 1-sigma, m.
    pub vertical_sigma: f64,
    /// 1-sigma per axis, m/s.
    pub velocity_sigma: f64,
}

impl GnssParams {
    /// u-blox NEO-M9N (datasheet UBX-19014285): horizontal position accuracy 2.0 m CEP,
    /// velocity accuracy 0.05 m/s, up to 25 Hz; flown at 10 Hz (PX4's u-blox configuration),
    /// 110 ms late (PX4's `EKF2_GPS_DELAY` default). The vertical error of a GNSS fix is about
    /// twice the horizontal one.
    pub const NEO_M9N: GnssParams = GnssParams {
        rate_hz: 10.0,
        delay_s: 0.11,
        horizontal_sigma: 2.0 / CEP_PER_SIGMA,
        vertical_sigma: 2.0 * 2.0 / CEP_PER_SIGMA,
        velocity_sigma: 0.05,
    };

    /// u-blox ZED-F9P with RTK corrections (datasheet UBX-17051259): horizontal position accuracy
    /// 0.01 m + 1 ppm CEP, vertical 0.01 m + 1 ppm R50 (0.6745 sigma), velocity 0.05 m/s; RTK at
    /// 10 Hz (of up to 20), 110 ms late as [`GnssParams::NEO_M9N`].
    pub const ZED_F9P_RTK: GnssParams = GnssParams {
        rate_hz: 10.0,
        delay_s: 0.11,
        horizontal_sigma: 0.01 / CEP_PER_SIGMA,
        vertical_sigma: 0.01 / 0.6745,
        velocity_sigma: 0.05,
    };

    /// The truth at 10 Hz, on time.
    pub const IDEAL: GnssParams = GnssParams {
        rate_hz: 10.0,
        delay_s: 0.0,
        horizontal_sigma: 0.0,
        vertical_sigma: 0.0,
        velocity_sigma: 0.0,
    };
}

/// A motion-capture system: position and attitude (body to world), late by `delay_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MocapParams {
    /// Hz
    pub rate_hz: f64,
    /// s
    pub delay_s: f64,
    /// 1-sigma per axis, m.
    pub position_sigma: f64,
    /// 1-sigma per axis, rad.
    pub attitude_sigma: f64,
}

impl MocapParams {
    /// A Vicon Vantage / OptiTrack Prime class system as labs fly quadcopters with it: 100 Hz
    /// (the cameras run 120-360 Hz), latency 5 ms (OptiTrack Prime 13: 4.2 ms), position noise
    /// 0.5 mm (OptiTrack's +-0.2 mm 3D accuracy, Vicon's sub-millimetre), attitude noise 0.1
    /// degree (markers about 0.1 m apart at 0.2 mm).
    pub const VICON: MocapParams = MocapParams {
        rate_hz: 100.0,
        delay_s: 0.005,
        position_sigma: 0.0005,
        attitude_sigma: 0.1 * DEG,
    };

    /// The truth at 100 Hz, on time.
    pub const IDEAL: MocapParams = MocapParams {
        rate_hz: 100.0,
        delay_s: 0.0,
        position_sigma: 0.0,
        attitude_sigma: 0.0,
    };
}

/// A barometer: altitude (world `z`), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroParams {
    /// Hz
    pub rate_hz: f64,
    /// 1-sigma, m.
    pub sigma: f64,
}

impl BaroParams {
    /// TE MS5611-01BA03 (datasheet): resolution 0.012 mbar RMS at OSR 4096 (about 0.1 m of
    /// altitude at sea level); read at 50 Hz.
    pub const MS5611: BaroParams = BaroParams {
        rate_hz: 50.0,
        sigma: 0.1,
    };

    /// The truth at 50 Hz.
    pub const IDEAL: BaroParams = BaroParams {
        rate_hz: 50.0,
        sigma: 0.0,
    };
}

/// A magnetometer: the earth's field in the body frame (FLU), gauss.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagParams {
    /// Hz
    pub rate_hz: f64,
    /// 1-sigma per axis, gauss.
    pub sigma: f64,
    /// The earth's field, world frame (ENU), gauss.
    pub field_world: Vector3<f64>,
}

/// 0.5 gauss, inclined 60 degrees down, pointing north (world `y`): mid-latitudes.
pub const FIELD_WORLD_DEFAULT: [f64; 3] = [0.0, 0.25, -0.433_012_701_892_219_3];

impl MagParams {
    /// iSentek IST8310 (datasheet): output noise 0.3 uT RMS (3 mG) in its low-noise mode; read at
    /// 50 Hz.
    pub const IST8310: MagParams = MagParams {
        rate_hz: 50.0,
        sigma: 0.003,
        field_world: Vector3::new(
            FIELD_WORLD_DEFAULT[0],
            FIELD_WORLD_DEFAULT[1],
            FIELD_WORLD_DEFAULT[2],
        ),
    };

    /// The truth at 50 Hz.
    pub const IDEAL: MagParams = MagParams {
        sigma: 0.0,
        ..MagParams::IST8310
    };
}

/// Every sensor the plant carries, resolved from `[sensors]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorParams {
    /// Seed of every noise and bias.
    pub seed: u64,
    /// Always fitted.
    pub imu: ImuParams,
    /// Fitted when `Some`.
    pub gnss: Option<GnssParams>,
    /// Fitted when `Some`.
    pub mocap: Option<MocapParams>,
    /// Fitted when `Some`.
    pub baro: Option<BaroParams>,
    /// Fitted when `Some`.
    pub mag: Option<MagParams>,
}

impl SensorParams {
    /// The sensors of a `[sensors]` table: each preset with its overrides.
    pub fn from_spec(spec: &SensorsSpec) -> SensorParams {
        SensorParams {
            seed: spec.seed,
            imu: imu(&spec.imu),
            gnss: spec.gnss.as_ref().map(gnss),
            mocap: spec.mocap.as_ref().map(mocap),
            baro: spec.baro.as_ref().map(baro),
            mag: spec.mag.as_ref().map(mag),
        }
    }

    /// Every sensor noise- and bias-free (the same rates and fits).
    pub fn ideal(&self) -> SensorParams {
        SensorParams {
            imu: ImuParams {
                rate_hz: self.imu.rate_hz,
                ..ImuParams::IDEAL
            },
            gnss: self.gnss.map(|g| GnssParams {
                rate_hz: g.rate_hz,
                ..GnssParams::IDEAL
            }),
            mocap: self.mocap.map(|m| MocapParams {
                rate_hz: m.rate_hz,
                ..MocapParams::IDEAL
            }),
            baro: self.baro.map(|b| BaroParams {
                rate_hz: b.rate_hz,
                ..BaroParams::IDEAL
            }),
            mag: self.mag.map(|m| MagParams { sigma: 0.0, ..m }),
            ..*self
        }
    }
}

fn imu(s: &ImuSpec) -> ImuParams {
    let p = match s.preset {
        ImuPreset::Icm42688p => ImuParams::ICM_42688_P,
        ImuPreset::Bmi088 => ImuParams::BMI088,
        ImuPreset::Ideal => ImuParams::IDEAL,
    };
    ImuParams {
        rate_hz: s.rate_hz.unwrap_or(p.rate_hz),
        gyro_noise_density: s.gyro_noise_density.unwrap_or(p.gyro_noise_density),
        gyro_bias_sigma: s.gyro_bias_sigma.unwrap_or(p.gyro_bias_sigma),
        gyro_bias_random_walk: s.gyro_bias_random_walk.unwrap_or(p.gyro_bias_random_walk),
        accel_noise_density: s.accel_noise_density.unwrap_or(p.accel_noise_density),
        accel_bias_sigma: s.accel_bias_sigma.unwrap_or(p.accel_bias_sigma),
        accel_bias_random_walk: s.accel_bias_random_walk.unwrap_or(p.accel_bias_random_walk),
    }
}

fn gnss(s: &GnssSpec) -> GnssParams {
    let p = match s.preset {
        GnssPreset::NeoM9n => GnssParams::NEO_M9N,
        GnssPreset::ZedF9pRtk => GnssParams::ZED_F9P_RTK,
        GnssPreset::Ideal => GnssParams::IDEAL,
    };
    GnssParams {
        rate_hz: s.rate_hz.unwrap_or(p.rate_hz),
        delay_s: s.delay_s.unwrap_or(p.delay_s),
        horizontal_sigma: s.horizontal_sigma.unwrap_or(p.horizontal_sigma),
        vertical_sigma: s.vertical_sigma.unwrap_or(p.vertical_sigma),
        velocity_sigma: s.velocity_sigma.unwrap_or(p.velocity_sigma),
    }
}

fn mocap(s: &MocapSpec) -> MocapParams {
    let p = match s.preset {
        MocapPreset::Vicon => MocapParams::VICON,
        MocapPreset::Ideal => MocapParams::IDEAL,
    };
    MocapParams {
        rate_hz: s.rate_hz.unwrap_or(p.rate_hz),
        delay_s: s.delay_s.unwrap_or(p.delay_s),
        position_sigma: s.position_sigma.unwrap_or(p.position_sigma),
        attitude_sigma: s.attitude_sigma.unwrap_or(p.attitude_sigma),
    }
}

fn baro(s: &BaroSpec) -> BaroParams {
    let p = match s.preset {
        BaroPreset::Ms5611 => BaroParams::MS5611,
        BaroPreset::Ideal => BaroParams::IDEAL,
    };
    BaroParams {
        rate_hz: s.rate_hz.unwrap_or(p.rate_hz),
        sigma: s.sigma.unwrap_or(p.sigma),
    }
}

fn mag(s: &MagSpec) -> MagParams {
    let p = match s.preset {
        MagPreset::Ist8310 => MagParams::IST8310,
        MagPreset::Ideal => MagParams::IDEAL,
    };
    MagParams {
        rate_hz: s.rate_hz.unwrap_or(p.rate_hz),
        sigma: s.sigma.unwrap_or(p.sigma),
        field_world: s.field_world.map_or(p.field_world, Vector3::from),
    }
}
