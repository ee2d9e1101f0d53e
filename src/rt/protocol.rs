//! The rig frame format (docs/rig-protocol.md is the normative description): a 32-byte
//! little-endian header (magic, version, kind, value count, epoch, flags, sequence number, time
//! stamp) followed by `f64` values. Encoding writes into a caller's buffer and decoding borrows
//! the datagram, so neither allocates. Decoding rejects anything malformed with a reason; it never
//! panics on bytes from the network.

use thiserror::Error;

/// `b"MLCR"`.
pub const MAGIC: [u8; 4] = *b"MLCR";
pub const VERSION: u8 = 1;
pub const HEADER_LEN: usize = 32;
/// Most values one frame may carry (keeps every frame inside one 2 KiB datagram).
pub const MAX_VALUES: usize = 252;
/// Largest frame on the wire.
pub const MAX_FRAME: usize = HEADER_LEN + 8 * MAX_VALUES;

/// Frame kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// Controller -> rig: who are you? (answered by `Describe`).
    Hello = 1,
    /// Rig -> controller: the plant's shape (see [`Description`]).
    Describe = 2,
    /// Controller -> rig: restart the plant; `epoch` is the new epoch, `seq` carries the seed.
    Reset = 3,
    /// Rig -> controller: sensor values sampled at `time_ns`, sequence `seq` of the epoch.
    Sensors = 4,
    /// Controller -> rig: actuation answering the `Sensors` frame with the same `seq`.
    Actuation = 5,
    /// Controller -> rig: stop streaming (the rig applies its safe command and goes idle).
    Bye = 6,
}

impl Kind {
    fn from_u8(b: u8) -> Option<Kind> {
        Some(match b {
            1 => Kind::Hello,
            2 => Kind::Describe,
            3 => Kind::Reset,
            4 => Kind::Sensors,
            5 => Kind::Actuation,
            6 => Kind::Bye,
            _ => return None,
        })
    }
}

/// Flag bits of a `Sensors` frame.
pub mod flags {
    /// The rig's own watchdog holds the safe command (no actuation frame arrived in time).
    pub const RIG_SAFE: u32 = 1;
    /// No new actuation arrived for the period just stepped; the previous command was held.
    pub const HELD: u32 = 2;
}

/// The header of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    pub kind: Kind,
    pub n_values: u16,
    pub epoch: u32,
    pub flags: u32,
    pub seq: u64,
    pub time_ns: u64,
}

/// Why a datagram was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
pub enum FrameError {
    #[error("frame of {0} bytes is shorter than the {HEADER_LEN}-byte header")]
    Short(usize),
    #[error("bad magic")]
    Magic,
    #[error("unsupported version {0} (this side speaks {VERSION})")]
    Version(u8),
    #[error("unknown frame kind {0}")]
    Kind(u8),
    #[error("frame says {declared} values but carries {bytes} bytes of values")]
    Length { declared: usize, bytes: usize },
    #[error("{0} values is more than {MAX_VALUES}")]
    TooMany(usize),
}

/// Encode a frame into `buf` (at least `HEADER_LEN + 8 * values.len()` bytes); returns its length.
pub fn encode(h: &Header, values: &[f64], buf: &mut [u8]) -> usize {
    assert!(
        values.len() <= MAX_VALUES,
        "frame with {} values",
        values.len()
    );
    let len = HEADER_LEN + 8 * values.len();
    let b = &mut buf[..len];
    b[0..4].copy_from_slice(&MAGIC);
    b[4] = VERSION;
    b[5] = h.kind as u8;
    b[6..8].copy_from_slice(&(values.len() as u16).to_le_bytes());
    b[8..12].copy_from_slice(&h.epoch.to_le_bytes());
    b[12..16].copy_from_slice(&h.flags.to_le_bytes());
    b[16..24].copy_from_slice(&h.seq.to_le_bytes());
    b[24..32].copy_from_slice(&h.time_ns.to_le_bytes());
    for (chunk, v) in b[HEADER_LEN..].chunks_exact_mut(8).zip(values) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
    len
}

/// A decoded frame borrowing its datagram.
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    pub header: Header,
    payload: &'a [u8],
}

impl<'a> Frame<'a> {
    pub fn n_values(&self) -> usize {
        self.header.n_values as usize
    }

    /// Value `i` (`i < n_values()`).
    pub fn value(&self, i: usize) -> f64 {
        let b = &self.payload[8 * i..8 * i + 8];
        f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])
    }

    /// Copy the values into `out` (`out.len() == n_values()`).
    pub fn values_into(&self, out: &mut [f64]) {
        for (o, chunk) in out.iter_mut().zip(self.payload.chunks_exact(8)) {
            *o = f64::from_le_bytes([
                chunk[0], chunk[1], chunk[2], chunk[3], chunk[4], chunk[5], chunk[6], chunk[7],
            ]);
        }
    }
}

/// Decode a datagram, checking magic, version, kind and length.
pub fn decode(buf: &[u8]) -> Result<Frame<'_>, FrameError> {
    if buf.len() < HEADER_LEN {
        return Err(FrameError::Short(buf.len()));
    }
    if buf[0..4] != MAGIC {
        return Err(FrameError::Magic);
    }
    if buf[4] != VERSION {
        return Err(FrameError::Version(buf[4]));
    }
    let kind = Kind::from_u8(buf[5]).ok_or(FrameError::Kind(buf[5]))?;
    let n = u16::from_le_bytes([buf[6], buf[7]]) as usize;
    if n > MAX_VALUES {
        return Err(FrameError::TooMany(n));
    }
    let payload = &buf[HEADER_LEN..];
    if payload.len() != 8 * n {
        return Err(FrameError::Length {
            declared: n,
            bytes: payload.len(),
        });
    }
    let u32_at = |i: usize| u32::from_le_bytes([buf[i], buf[i + 1], buf[i + 2], buf[i + 3]]);
    let u64_at = |i: usize| {
        let mut a = [0u8; 8];
        a.copy_from_slice(&buf[i..i + 8]);
        u64::from_le_bytes(a)
    };
    Ok(Frame {
        header: Header {
            kind,
            n_values: n as u16,
            epoch: u32_at(8),
            flags: u32_at(12),
            seq: u64_at(16),
            time_ns: u64_at(24),
        },
        payload,
    })
}

/// The plant's shape as a rig describes it in a `Describe` frame. Encoded as values:
/// `[dt, n_sensors, n_actuators, kind (0 on/off, 1 continuous), min, max, n_feedback,
/// feedback..., n_probes, probes..., safe command (n_actuators values)]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Description {
    pub dt: f64,
    pub n_sensors: usize,
    pub n_actuators: usize,
    pub continuous: Option<(f64, f64)>,
    pub feedback: Vec<usize>,
    pub probes: Vec<usize>,
    pub safe: Vec<f64>,
}

impl Description {
    pub fn to_values(&self) -> Vec<f64> {
        let mut v = vec![
            self.dt,
            self.n_sensors as f64,
            self.n_actuators as f64,
            if self.continuous.is_some() { 1.0 } else { 0.0 },
            self.continuous.map_or(0.0, |c| c.0),
            self.continuous.map_or(0.0, |c| c.1),
            self.feedback.len() as f64,
        ];
        v.extend(self.feedback.iter().map(|&i| i as f64));
        v.push(self.probes.len() as f64);
        v.extend(self.probes.iter().map(|&i| i as f64));
        v.extend_from_slice(&self.safe);
        v
    }

    /// Parse and check a description (indices in range, counts consistent, dt positive).
    pub fn from_values(v: &[f64]) -> Result<Description, String> {
        let mut it = v.iter().copied();
        let mut next = |what: &str| {
            it.next()
                .ok_or_else(|| format!("description ends before {what}"))
        };
        let count = |x: f64, what: &str| -> Result<usize, String> {
            if x.is_finite() && x >= 0.0 && x.fract() == 0.0 && x <= MAX_VALUES as f64 {
                Ok(x as usize)
            } else {
                Err(format!("{what} = {x} is not a count in 0..={MAX_VALUES}"))
            }
        };
        let dt = next("dt")?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(format!("dt = {dt} must be finite and > 0"));
        }
        let n_sensors = count(next("n_sensors")?, "n_sensors")?;
        let n_actuators = count(next("n_actuators")?, "n_actuators")?;
        let kind = next("kind")?;
        let (min, max) = (next("min")?, next("max")?);
        let continuous = match kind {
            0.0 => None,
            1.0 if min <= max => Some((min, max)),
            _ => {
                return Err(format!(
                    "actuator kind {kind} with range [{min}, {max}] is invalid"
                ));
            }
        };
        let n_fb = count(next("n_feedback")?, "n_feedback")?;
        let mut feedback = Vec::with_capacity(n_fb);
        for _ in 0..n_fb {
            let i = count(next("feedback index")?, "feedback index")?;
            if i >= n_sensors {
                return Err(format!("feedback index {i} >= n_sensors {n_sensors}"));
            }
            feedback.push(i);
        }
        let n_p = count(next("n_probes")?, "n_probes")?;
        let mut probes = Vec::with_capacity(n_p);
        for _ in 0..n_p {
            let i = count(next("probe index")?, "probe index")?;
            if i >= n_sensors {
                return Err(format!("probe index {i} >= n_sensors {n_sensors}"));
            }
            probes.push(i);
        }
        let mut safe = Vec::with_capacity(n_actuators);
        for _ in 0..n_actuators {
            safe.push(next("safe command")?);
        }
        if it.next().is_some() {
            return Err("description has trailing values".into());
        }
        Ok(Description {
            dt,
            n_sensors,
            n_actuators,
            continuous,
            feedback,
            probes,
            safe,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(kind: Kind) -> Header {
        Header {
            kind,
            n_values: 0,
            epoch: 7,
            flags: flags::HELD,
            seq: 0x0102_0304_0506_0708,
            time_ns: 42,
        }
    }

    #[test]
    fn round_trip_is_little_endian() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&header(Kind::Sensors), &[1.5, -2.0], &mut buf);
        assert_eq!(n, 48);
        assert_eq!(&buf[0..4], b"MLCR");
        assert_eq!(buf[16], 0x08, "seq is little-endian");
        assert_eq!(&buf[32..40], &1.5f64.to_le_bytes());
        let f = decode(&buf[..n]).unwrap();
        assert_eq!(f.header.kind, Kind::Sensors);
        assert_eq!(f.header.epoch, 7);
        assert_eq!(f.header.flags, flags::HELD);
        assert_eq!(f.header.seq, 0x0102_0304_0506_0708);
        assert_eq!(f.header.time_ns, 42);
        let mut v = [0.0; 2];
        f.values_into(&mut v);
        assert_eq!(v, [1.5, -2.0]);
        assert_eq!(f.value(1), -2.0);
    }

    #[test]
    fn malformed_frames_are_rejected_with_a_reason() {
        let mut buf = [0u8; MAX_FRAME];
        let n = encode(&header(Kind::Actuation), &[1.0], &mut buf);
        assert_eq!(decode(&buf[..10]).unwrap_err(), FrameError::Short(10));
        assert!(matches!(
            decode(&buf[..n - 1]).unwrap_err(),
            FrameError::Length {
                declared: 1,
                bytes: 7
            }
        ));
        let mut bad = buf;
        bad[0] = b'X';
        assert_eq!(decode(&bad[..n]).unwrap_err(), FrameError::Magic);
        let mut bad = buf;
        bad[4] = 2;
        assert_eq!(decode(&bad[..n]).unwrap_err(), FrameError::Version(2));
        let mut bad = buf;
        bad[5] = 99;
        assert_eq!(decode(&bad[..n]).unwrap_err(), FrameError::Kind(99));
        let mut bad = buf;
        bad[6..8].copy_from_slice(&1000u16.to_le_bytes());
        assert_eq!(decode(&bad[..n]).unwrap_err(), FrameError::TooMany(1000));
    }

    #[test]
    fn description_round_trips_and_checks_indices() {
        let d = Description {
            dt: 1e-3,
            n_sensors: 21,
            n_actuators: 1,
            continuous: None,
            feedback: (0..21).step_by(3).collect(),
            probes: (0..21).collect(),
            safe: vec![0.0],
        };
        assert_eq!(Description::from_values(&d.to_values()).unwrap(), d);
        let mut v = d.to_values();
        v[7] = 21.0; // first feedback index out of range
        assert!(
            Description::from_values(&v)
                .unwrap_err()
                .contains("feedback index 21")
        );
        assert!(
            Description::from_values(&v[..5])
                .unwrap_err()
                .contains("ends before")
        );
    }
}
