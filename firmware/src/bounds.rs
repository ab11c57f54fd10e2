//! The documented ranges of configuration values. Every setting that comes from outside (a
//! config file, the API, the Pi) is checked against its range where it comes in, and a refusal
//! names the field, its value and the range, so a typo reads as one line instead of a robot
//! that misbehaves later.

use core::fmt;

/// How deep a field may sit in its configuration: 6, as in
/// `runtime.navigation.motion.pure_pursuit.limits.max_speed_mps`; few, to keep the error small.
const MAX_DEPTH: usize = 6;

/// A setting outside its range (or not a finite number).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutOfRange {
    /// The field's path, outermost section first; unused places are empty. Built without
    /// allocating, since the firmware has no heap.
    path: [&'static str; MAX_DEPTH],
    /// The value given.
    pub value: f64,
    /// The smallest value allowed.
    pub min: f64,
    /// The largest value allowed.
    pub max: f64,
}

/// Checks that `value` is finite and within `min…max` (both inclusive).
pub fn check(field: &'static str, value: f64, min: f64, max: f64) -> Result<(), OutOfRange> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(())
    } else {
        let mut path = [""; MAX_DEPTH];
        path[0] = field;
        Err(OutOfRange {
            path,
            value,
            min,
            max,
        })
    }
}

impl OutOfRange {
    /// The same refusal, for the field inside `section`: checks nest as their structs do.
    pub fn within(mut self, section: &'static str) -> Self {
        // The innermost names are kept when the path is deeper than it may be.
        self.path.copy_within(0..MAX_DEPTH - 1, 1);
        self.path[0] = section;
        self
    }

    /// The field's path, outermost first.
    pub fn field(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.path.iter().copied().filter(|s| !s.is_empty())
    }
}

/// A number as a person reads it: plain when it is ordinary, in exponent form when it is huge
/// or tiny (so `1e308` does not print as 309 digits).
pub struct Readable(pub f64);

impl fmt::Display for Readable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let magnitude = self.0.abs();
        if self.0 != 0.0 && magnitude.is_finite() && !(1e-4..1e7).contains(&magnitude) {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

impl fmt::Display for OutOfRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, name) in self.field().enumerate() {
            if i > 0 {
                f.write_str(".")?;
            }
            f.write_str(name)?;
        }
        write!(
            f,
            " = {} is outside its range {}…{}",
            Readable(self.value),
            Readable(self.min),
            Readable(self.max)
        )
    }
}

impl core::error::Error for OutOfRange {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_inside_the_range_pass_and_the_ends_are_inclusive() {
        assert_eq!(check("a", 0.5, 0.0, 1.0), Ok(()));
        assert_eq!(check("a", 0.0, 0.0, 1.0), Ok(()));
        assert_eq!(check("a", 1.0, 0.0, 1.0), Ok(()));
    }

    #[test]
    fn values_outside_and_non_numbers_are_refused_naming_the_field() {
        for bad in [-0.1, 1.1, f64::NAN, f64::INFINITY, -1e308] {
            let e = check("kp", bad, 0.0, 1.0).expect_err("refused");
            assert!(e.field().eq(["kp"]));
        }
        let e = check("kp", 1e308, 0.0, 100.0).expect_err("refused");
        assert_eq!(e.to_string(), "kp = 1e308 is outside its range 0…100");
    }

    #[test]
    fn a_refusal_inside_sections_names_the_whole_path() {
        let e = check("kp", -1.0, 0.0, 10.0)
            .map_err(|e| e.within("wheel").within("controller"))
            .expect_err("refused");
        assert_eq!(
            e.to_string(),
            "controller.wheel.kp = -1 is outside its range 0…10"
        );
    }
}
