//! The vocabulary of config validation, shared by the configs that report every violation at once
//! (`gp::GpConfig`, `campaign::CampaignConfig`): a [`Violation`] names its field path and what is
//! allowed, and a [`Check`] collects them with the range checks those configs have in common, so
//! a bound reads the same wherever it is checked. Each config wraps the list in its own
//! `Violations`, whose message says which config it is. Imports nothing of ours.

use std::fmt;

use serde::{Deserialize, Serialize};

/// One violation: the field path and what is allowed.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Violation {
    pub field: String,
    pub message: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// `{what}: {field}: {message}; {field}: {message}; ...`, the message of a list of violations.
pub fn write_list(f: &mut fmt::Formatter<'_>, what: &str, list: &[Violation]) -> fmt::Result {
    write!(f, "{what}: ")?;
    for (i, v) in list.iter().enumerate() {
        if i > 0 {
            f.write_str("; ")?;
        }
        write!(f, "{v}")?;
    }
    Ok(())
}

/// The field paths of `list`, in order (handy for forms and tests).
pub fn fields(list: &[Violation]) -> Vec<&str> {
    list.iter().map(|v| v.field.as_str()).collect()
}

/// Collects the violations of one validation pass.
#[derive(Debug, Default)]
pub struct Check(Vec<Violation>);

impl Check {
    pub fn new() -> Check {
        Check::default()
    }

    pub fn fail(&mut self, field: impl Into<String>, message: impl Into<String>) {
        self.0.push(Violation {
            field: field.into(),
            message: message.into(),
        });
    }

    /// Violations found elsewhere (a nested config's own validation), in their order.
    pub fn extend(&mut self, violations: impl IntoIterator<Item = Violation>) {
        self.0.extend(violations);
    }

    /// `lo <= v <= hi`.
    pub fn range_usize(&mut self, field: &str, v: usize, lo: usize, hi: usize) -> bool {
        let ok = (lo..=hi).contains(&v);
        if !ok {
            self.fail(field, format!("must be between {lo} and {hi}, got {v}"));
        }
        ok
    }

    /// `0 <= v <= 1`.
    pub fn probability(&mut self, field: &str, v: f64) -> bool {
        let ok = (0.0..=1.0).contains(&v);
        if !ok {
            self.fail(
                field,
                format!("must be a probability between 0 and 1, got {v}"),
            );
        }
        ok
    }

    /// A finite `0 <= v <= 1e6`.
    pub fn weight(&mut self, field: &str, v: f64) -> bool {
        let ok = v.is_finite() && (0.0..=1e6).contains(&v);
        if !ok {
            self.fail(
                field,
                format!("must be a weight between 0 and 1e6, got {v}"),
            );
        }
        ok
    }

    /// A finite `lo < v <= hi` (open below) or `lo <= v <= hi`.
    pub fn real(&mut self, field: &str, v: f64, lo: f64, hi: f64, open_below: bool) -> bool {
        let ok = v.is_finite() && v <= hi && if open_below { v > lo } else { v >= lo };
        if !ok {
            let left = if open_below { "(" } else { "[" };
            self.fail(field, format!("must be in {left}{lo}, {hi}], got {v}"));
        }
        ok
    }

    /// `Ok` without violations, else every violation in the order found.
    pub fn finish(self) -> Result<(), Vec<Violation>> {
        if self.0.is_empty() {
            Ok(())
        } else {
            Err(self.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_check_keeps_every_violation_in_order_with_its_bound() {
        let mut c = Check::new();
        assert!(c.range_usize("a", 3, 1, 3));
        assert!(!c.range_usize("b", 0, 1, 3));
        assert!(!c.real("c", 0.0, 0.0, 1.0, true));
        assert!(c.real("c", 0.0, 0.0, 1.0, false));
        assert!(!c.real("d", f64::NAN, 0.0, 1.0, false));
        assert!(!c.probability("e", 1.5));
        assert!(!c.weight("f", f64::INFINITY));
        let v = c.finish().unwrap_err();
        assert_eq!(fields(&v), ["b", "c", "d", "e", "f"]);
        assert_eq!(v[0].message, "must be between 1 and 3, got 0");
        assert_eq!(v[1].message, "must be in (0, 1], got 0");
        assert!(Check::new().finish().is_ok());
    }
}
