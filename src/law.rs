//! The contract of a control law: a function from an input vector to `m` outputs, and the layout
//! of that input vector. Imports nothing of ours, so a plant-side loop and the GP side can share it
//! without either knowing the other.

use serde::{Deserialize, Serialize};

/// A compiled or interpreted control law `b = f(inputs)`.
///
/// `eval` must not allocate: it runs inside the 1 kHz loop.
pub trait Law: Send + Sync {
    /// Length of the input slice `eval` expects (see [`InputLayout::len`]).
    fn n_inputs(&self) -> usize;
    /// Number of outputs (actuation commands) `eval` writes.
    fn n_outputs(&self) -> usize;
    /// Evaluate the law. `inputs.len() >= n_inputs()` and `outputs.len() >= n_outputs()`;
    /// implementations panic otherwise rather than read out of bounds.
    fn eval(&self, inputs: &[f64], outputs: &mut [f64]);
}

/// The kinds of law input, in the order they appear in the input vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum InputKind {
    /// `S_i`: sensor signal (for the mixing layer the velocity fluctuation u' of a feedback sensor).
    Sensor,
    /// `H_k`: harmonic input `sin(2 pi f_k t)`.
    Harmonic,
    /// `B_j`: the previous actuation command of output `j`.
    LastActuation,
    /// `F_i`: low-pass-filtered sensor `i`.
    Filtered,
}

impl InputKind {
    pub const ALL: [InputKind; 4] = [
        InputKind::Sensor,
        InputKind::Harmonic,
        InputKind::LastActuation,
        InputKind::Filtered,
    ];

    /// The letter used in the LISP dialect (`S0`, `H1`, `B0`, `F2`).
    pub fn letter(self) -> char {
        match self {
            InputKind::Sensor => 'S',
            InputKind::Harmonic => 'H',
            InputKind::LastActuation => 'B',
            InputKind::Filtered => 'F',
        }
    }

    pub fn from_letter(c: char) -> Option<InputKind> {
        InputKind::ALL.into_iter().find(|k| k.letter() == c)
    }
}

/// How many inputs of each kind a law sees; the input vector is `S.. H.. B.. F..`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputLayout {
    pub sensors: usize,
    #[serde(default)]
    pub harmonics: usize,
    #[serde(default)]
    pub last_actuation: usize,
    #[serde(default)]
    pub filtered: usize,
}

impl InputLayout {
    /// Only sensors, the paper's setting.
    pub fn sensors(n: usize) -> Self {
        InputLayout {
            sensors: n,
            ..Default::default()
        }
    }

    pub fn count(&self, kind: InputKind) -> usize {
        match kind {
            InputKind::Sensor => self.sensors,
            InputKind::Harmonic => self.harmonics,
            InputKind::LastActuation => self.last_actuation,
            InputKind::Filtered => self.filtered,
        }
    }

    /// Offset of the first input of `kind` in the input vector.
    pub fn offset(&self, kind: InputKind) -> usize {
        match kind {
            InputKind::Sensor => 0,
            InputKind::Harmonic => self.sensors,
            InputKind::LastActuation => self.sensors + self.harmonics,
            InputKind::Filtered => self.sensors + self.harmonics + self.last_actuation,
        }
    }

    /// Position of input `kind[index]` in the input vector, or `None` when out of range.
    pub fn position(&self, kind: InputKind, index: usize) -> Option<usize> {
        (index < self.count(kind)).then(|| self.offset(kind) + index)
    }

    /// Total length of the input vector.
    pub fn len(&self) -> usize {
        self.sensors + self.harmonics + self.last_actuation + self.filtered
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_orders_s_h_b_f() {
        let l = InputLayout {
            sensors: 7,
            harmonics: 2,
            last_actuation: 1,
            filtered: 7,
        };
        assert_eq!(l.len(), 17);
        assert_eq!(l.position(InputKind::Sensor, 6), Some(6));
        assert_eq!(l.position(InputKind::Sensor, 7), None);
        assert_eq!(l.position(InputKind::Harmonic, 0), Some(7));
        assert_eq!(l.position(InputKind::LastActuation, 0), Some(9));
        assert_eq!(l.position(InputKind::Filtered, 6), Some(16));
        assert_eq!(l.position(InputKind::Filtered, 7), None);
    }

    #[test]
    fn letters_round_trip() {
        for k in InputKind::ALL {
            assert_eq!(InputKind::from_letter(k.letter()), Some(k));
        }
        assert_eq!(InputKind::from_letter('X'), None);
    }
}
