//! The wire encoding of the samples that cross the gateway: one documented, versioned format
//! for every sample type of `igc::msg`, independent of the compiler's struct layout.
//!
//! A sample on a Zenoh key `igc/<run>/<topic>` is:
//!
//! | byte | what |
//! | --- | --- |
//! | 0 | [`FORMAT_VERSION`] (4; 3 had no actuator phase, 2 no setpoint phase and 19 live parameters, 1 had byte-wide failsafe codes): the layout of everything below |
//! | 1 | type tag ([`Encoded::TAG`]: 1 state, 2 field, 3 setpoint, 4 actuator, 5 params, 6 params/request, 7 heartbeat) |
//! | 2.. | the fields of the `#[repr(C)]` type in declaration order, each little-endian (`f64` as its IEEE 754 bits, so NaN payloads and signed zeros pass unchanged), arrays element by element, the `Header` as its five fields; padding (`_pad`, `_pad2`) is not sent and reads as zero |
//!
//! So a body has a fixed length per type ([`Encoded::LEN`]), and a sample of another length,
//! version or tag is refused with what it was ([`WireError`]), never read partly. The core's
//! versioned `TYPE_NAME`s are pinned by a test here: a change of layout in `core/src/msg.rs`
//! fails it until this format is bumped with it.

use igc::msg::{
    ActuatorMsg, FieldMsg, Header, ParamRequestMsg, ParamsMsg, SetpointMsg, StateMsg, Wire,
};
use igc_runtime::heartbeat::Beat;
use std::fmt;

/// The layout of the bytes after the two header bytes.
pub const FORMAT_VERSION: u8 = 4;

/// Bytes before the body: format version and type tag.
pub const PREFIX: usize = 2;

/// Why bytes are not a sample of the expected type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum WireError {
    /// Fewer bytes than the two header bytes.
    Short {
        /// The bytes there were.
        len: usize,
    },
    /// A format version this gateway does not read.
    Version {
        /// The version found.
        found: u8,
    },
    /// A sample of another type.
    Tag {
        /// The tag found.
        found: u8,
        /// The expected type's tag.
        expected: u8,
        /// The expected type.
        type_name: &'static str,
    },
    /// A sample of the right type but the wrong length.
    Length {
        /// The length found, bytes.
        found: usize,
        /// The expected type's length, bytes.
        expected: usize,
        /// The expected type.
        type_name: &'static str,
    },
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WireError::Short { len } => write!(
                f,
                "a sample of {len} bytes: shorter than the {PREFIX}-byte header"
            ),
            WireError::Version { found } => write!(
                f,
                "wire format version {found}, this gateway reads version {FORMAT_VERSION}"
            ),
            WireError::Tag {
                found,
                expected,
                type_name,
            } => write!(
                f,
                "type tag {found} ({}) where {type_name} (tag {expected}) was expected",
                tag_name(*found)
            ),
            WireError::Length {
                found,
                expected,
                type_name,
            } => write!(
                f,
                "a {type_name} of {found} bytes, its encoding has {expected}"
            ),
        }
    }
}

impl std::error::Error for WireError {}

/// The name of a type tag, for errors.
pub fn tag_name(tag: u8) -> &'static str {
    match tag {
        StateMsg::TAG => "state",
        FieldMsg::TAG => "field",
        SetpointMsg::TAG => "setpoint",
        ActuatorMsg::TAG => "actuator",
        ParamsMsg::TAG => "params",
        ParamRequestMsg::TAG => "params/request",
        Beat::TAG => "heartbeat",
        _ => "unknown",
    }
}

/// A sample type with its wire encoding.
pub trait Encoded: Wire + Default {
    /// Byte 1 of the encoding.
    const TAG: u8;
    /// Bytes of the whole encoding (header bytes included).
    const LEN: usize;
    /// Appends the body (little-endian fields, in order).
    fn put(&self, w: &mut Vec<u8>);
    /// Reads the body; `r` has exactly `LEN - PREFIX` bytes (checked by [`decode`]).
    fn get(r: &mut Reader<'_>) -> Self;
}

/// The encoding of `m`, appended to `out` (cleared first).
pub fn encode_into<T: Encoded>(m: &T, out: &mut Vec<u8>) {
    out.clear();
    out.reserve(T::LEN);
    out.push(FORMAT_VERSION);
    out.push(T::TAG);
    m.put(out);
    debug_assert_eq!(out.len(), T::LEN, "{}", T::TYPE_NAME);
}

/// The encoding of `m`.
pub fn encode<T: Encoded>(m: &T) -> Vec<u8> {
    let mut v = Vec::with_capacity(T::LEN);
    encode_into(m, &mut v);
    v
}

/// The sample in `bytes`, or why they are not one of type `T`.
pub fn decode<T: Encoded>(bytes: &[u8]) -> Result<T, WireError> {
    if bytes.len() < PREFIX {
        return Err(WireError::Short { len: bytes.len() });
    }
    if bytes[0] != FORMAT_VERSION {
        return Err(WireError::Version { found: bytes[0] });
    }
    if bytes[1] != T::TAG {
        return Err(WireError::Tag {
            found: bytes[1],
            expected: T::TAG,
            type_name: T::TYPE_NAME,
        });
    }
    if bytes.len() != T::LEN {
        return Err(WireError::Length {
            found: bytes.len(),
            expected: T::LEN,
            type_name: T::TYPE_NAME,
        });
    }
    let mut r = Reader {
        bytes: &bytes[PREFIX..],
    };
    let m = T::get(&mut r);
    debug_assert!(r.bytes.is_empty());
    Ok(m)
}

/// Reads fields off a body whose length was checked.
pub struct Reader<'a> {
    bytes: &'a [u8],
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let (head, rest) = self.bytes.split_at(N);
        self.bytes = rest;
        head.try_into().expect("split_at gave N bytes")
    }
}

/// One field's encoding.
pub trait Field: Sized {
    /// Its bytes.
    const LEN: usize;
    /// Appends it, little-endian.
    fn put(&self, w: &mut Vec<u8>);
    /// Reads it (the length was checked before).
    fn get(r: &mut Reader<'_>) -> Self;
}

macro_rules! number {
    ($($t:ty),*) => {$(
        impl Field for $t {
            const LEN: usize = std::mem::size_of::<$t>();
            fn put(&self, w: &mut Vec<u8>) {
                w.extend_from_slice(&self.to_le_bytes());
            }
            fn get(r: &mut Reader<'_>) -> Self {
                <$t>::from_le_bytes(r.take())
            }
        }
    )*};
}
// `f64::to_le_bytes` is its bit pattern: NaN payloads and -0.0 survive.
number!(u8, u16, u32, u64, f64);

impl<T: Field + Copy + Default, const N: usize> Field for [T; N] {
    const LEN: usize = N * T::LEN;
    fn put(&self, w: &mut Vec<u8>) {
        for x in self {
            x.put(w);
        }
    }
    fn get(r: &mut Reader<'_>) -> Self {
        let mut a = [T::default(); N];
        for x in &mut a {
            *x = T::get(r);
        }
        a
    }
}

/// Implements [`Field`] (and [`Encoded`] when a tag is given) from the list of fields, in
/// declaration order; fields left out (padding) read as their default, zero.
macro_rules! fields {
    ($t:ty { $($f:ident),* $(,)? }) => {
        impl Field for $t {
            const LEN: usize = 0 $(+ field_len(|m: &$t| m.$f))*;
            fn put(&self, w: &mut Vec<u8>) {
                $( Field::put(&self.$f, w); )*
            }
            fn get(r: &mut Reader<'_>) -> Self {
                let mut m = <$t>::default();
                $( m.$f = Field::get(r); )*
                m
            }
        }
    };
    ($t:ty, tag $tag:expr, { $($f:ident),* $(,)? }) => {
        fields!($t { $($f),* });
        impl Encoded for $t {
            const TAG: u8 = $tag;
            const LEN: usize = PREFIX + <$t as Field>::LEN;
            fn put(&self, w: &mut Vec<u8>) {
                Field::put(self, w)
            }
            fn get(r: &mut Reader<'_>) -> Self {
                Field::get(r)
            }
        }
    };
}

/// The encoded length of a field, from an accessor (so the field list names each field once).
const fn field_len<M, F: Field>(_: fn(&M) -> F) -> usize {
    F::LEN
}

fields!(Header {
    t,
    seq,
    stamp_ns,
    source_seq,
    source_stamp_ns
});

fields!(StateMsg, tag 1, {
    header,
    p,
    v,
    q,
    omega_world,
    rotor_forces,
    applied_thrust,
    applied_torque_world,
    applied_rotor_commands,
    failsafe,
    applied_saturation,
    param_rev,
});

fields!(FieldMsg, tag 2, {
    header,
    f,
    df_dp,
    df_dt,
    d,
    r_star,
    s_star,
    obs_dist,
    psi_field,
    eta_g,
    mode,
    curve_too_fast,
});

fields!(SetpointMsg, tag 3, {
    header,
    thrust,
    o_d,
    omega_d,
    omega_d_dot,
    a,
    z_p,
    z_v,
    z_vi,
    v_pv,
    flags,
    phase,
    failsafe,
});

fields!(ActuatorMsg, tag 4, {
    header,
    mode,
    phase,
    failsafe,
    thrust,
    torque_world,
    omega_body,
    z_o,
    z_w,
    z_wi,
    phi,
    v_ow,
});

fields!(ParamsMsg, tag 5, {
    header,
    rev,
    request_id,
    param,
    source,
    status,
    present,
    previous,
    requested,
    values,
});

fields!(ParamRequestMsg, tag 6, {
    header,
    id,
    param,
    value,
});

fields!(Beat, tag 7, { header, pid });

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (no dependency): xorshift64*.
    struct Bits(u64);
    impl Bits {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
    }

    /// The bytes of a plain `#[repr(C)]` sample as it lies in memory.
    fn raw<T: Copy>(m: &T) -> Vec<u8> {
        // SAFETY: every sample type is `#[repr(C)]` of numbers with explicit padding fields,
        // so all `size_of::<T>()` bytes are initialised.
        unsafe { std::slice::from_raw_parts(m as *const T as *const u8, std::mem::size_of::<T>()) }
            .to_vec()
    }

    /// A sample whose every byte is random (any bit pattern is a valid number: NaNs with
    /// payloads, subnormals, -0.0), then `clear` zeroes its padding.
    fn random<T: Encoded>(bits: &mut Bits, clear: impl Fn(&mut T)) -> T {
        let mut m = T::default();
        let n = std::mem::size_of::<T>();
        let mut bytes = Vec::with_capacity(n + 8);
        while bytes.len() < n {
            bytes.extend_from_slice(&bits.next().to_le_bytes());
        }
        // SAFETY: `T` is `#[repr(C)]` of integers and floats only (no bool, enum or pointer),
        // for which every bit pattern is valid; `n` bytes are copied into its own storage.
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), &mut m as *mut T as *mut u8, n) };
        clear(&mut m);
        m
    }

    /// Round trip is bit-exact on every byte that is not padding, for many random samples, and
    /// the encoding has exactly the bytes of the struct less its padding.
    fn round_trip<T: Encoded>(pad_bytes: usize, clear: impl Fn(&mut T)) {
        assert_eq!(
            T::LEN,
            PREFIX + std::mem::size_of::<T>() - pad_bytes,
            "{}: a field is missing from its wire encoding (or padding was miscounted)",
            T::TYPE_NAME
        );
        let mut bits = Bits(0x9e37_79b9_7f4a_7c15 ^ T::TAG as u64);
        for _ in 0..200 {
            let m: T = random(&mut bits, &clear);
            let bytes = encode(&m);
            assert_eq!(bytes.len(), T::LEN);
            assert_eq!(&bytes[..2], &[FORMAT_VERSION, T::TAG]);
            let back: T = decode(&bytes).unwrap();
            assert_eq!(raw(&back), raw(&m), "{}", T::TYPE_NAME);
        }
    }

    #[test]
    fn every_sample_type_round_trips_bit_exact() {
        round_trip::<StateMsg>(1, |m| m._pad = [0; 1]);
        round_trip::<FieldMsg>(6, |m| m._pad = [0; 6]);
        round_trip::<SetpointMsg>(4, |m| m._pad = [0; 4]);
        round_trip::<ActuatorMsg>(4, |m| m._pad = [0; 4]);
        round_trip::<ParamsMsg>(9, |m| {
            m._pad = [0; 5];
            m._pad2 = [0; 4];
        });
        round_trip::<ParamRequestMsg>(3, |m| m._pad = [0; 3]);
        round_trip::<Beat>(4, |m| m._pad = [0; 4]);
    }

    #[test]
    fn special_floats_keep_their_bits() {
        let nan = f64::from_bits(0x7ff8_dead_beef_0001);
        let m = SetpointMsg {
            thrust: nan,
            v_pv: -0.0,
            a: [f64::INFINITY, f64::MIN_POSITIVE / 2.0, f64::NEG_INFINITY],
            ..Default::default()
        };
        let back: SetpointMsg = decode(&encode(&m)).unwrap();
        assert_eq!(back.thrust.to_bits(), nan.to_bits());
        assert_eq!(back.v_pv.to_bits(), (-0.0f64).to_bits());
        assert_eq!(back.a.map(f64::to_bits), m.a.map(f64::to_bits));
    }

    #[test]
    fn fields_are_little_endian_in_declaration_order() {
        let m = ParamRequestMsg {
            header: Header {
                t: 1.5,
                seq: 0x0102_0304_0506_0708,
                ..Default::default()
            },
            id: 0xa1b2_c3d4,
            param: 7,
            value: -2.0,
            ..Default::default()
        };
        let b = encode(&m);
        assert_eq!(b[0..2], [FORMAT_VERSION, 6]);
        assert_eq!(b[2..10], 1.5f64.to_bits().to_le_bytes());
        assert_eq!(b[10..18], [8, 7, 6, 5, 4, 3, 2, 1]);
        let body = 2 + 40; // after the header's five 8-byte fields
        assert_eq!(b[body..body + 4], [0xd4, 0xc3, 0xb2, 0xa1]);
        assert_eq!(b[body + 4], 7);
        assert_eq!(b[body + 5..body + 13], (-2.0f64).to_bits().to_le_bytes());
        assert_eq!(b.len(), body + 13);
    }

    #[test]
    fn wrong_version_tag_or_length_is_refused_and_said() {
        let good = encode(&StateMsg::default());
        let mut v = good.clone();
        v[0] = 1;
        let e = decode::<StateMsg>(&v).unwrap_err();
        assert_eq!(e, WireError::Version { found: 1 });
        assert!(e.to_string().contains("version 1"), "{e}");
        let e = decode::<SetpointMsg>(&good).unwrap_err();
        assert!(
            e.to_string().contains("tag 1 (state)") && e.to_string().contains("SetpointMsg"),
            "{e}"
        );
        for len in [0, 1, 2, good.len() - 1] {
            assert!(decode::<StateMsg>(&good[..len]).is_err(), "{len} bytes");
        }
        let mut long = good.clone();
        long.push(0);
        let e = decode::<StateMsg>(&long).unwrap_err();
        assert!(
            e.to_string().contains(&format!(
                "{} bytes, its encoding has {}",
                good.len() + 1,
                good.len()
            )),
            "{e}"
        );
    }

    /// The layouts this format describes. A change of a type in `core/src/msg.rs` bumps its
    /// `TYPE_NAME`; then this fails until the field list above and [`FORMAT_VERSION`] follow.
    #[test]
    fn the_core_layouts_are_the_ones_this_format_describes() {
        assert_eq!(StateMsg::TYPE_NAME, "igc::StateMsg.v4");
        assert_eq!(FieldMsg::TYPE_NAME, "igc::FieldMsg.v1");
        assert_eq!(SetpointMsg::TYPE_NAME, "igc::SetpointMsg.v4");
        assert_eq!(ActuatorMsg::TYPE_NAME, "igc::ActuatorMsg.v4");
        assert_eq!(ParamsMsg::TYPE_NAME, "igc::ParamsMsg.v2");
        assert_eq!(ParamRequestMsg::TYPE_NAME, "igc::ParamRequestMsg.v1");
        assert_eq!(Beat::TYPE_NAME, "igc::Beat.v1");
        let tags = [1, 2, 3, 4, 5, 6].map(tag_name);
        assert!(!tags.contains(&"unknown"));
        assert_eq!(tag_name(0), "unknown");
    }
}
