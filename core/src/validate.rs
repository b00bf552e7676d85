//! One vocabulary for validating settings and data, shared by every direx crate.
//!
//! The checks return [`Invalid`], a small `Copy` error naming the offending setting or
//! vector (and the index of the first bad entry). Every crate above this one nests it
//! unchanged (`Invalid(#[from] direx_core::Invalid)` in its error enum), so a message reads
//! the same whichever crate raised it; this crate's own [`Error`](crate::Error) spells the
//! three cases as its variants.
//!
//! Configurations are validated the same way everywhere: a raw, serialisable config has a
//! `check(self)` that returns the validated form (the part ready to use, or [`Valid`]`<T>`
//! for configs that are pure data, through the [`Check`] trait). Parts a check needs beyond
//! the config (e.g. a task's ILC model) are builder steps on the checked value, not extra
//! arguments of `check`.

use std::fmt;

/// A number as a message shows it: as Rust prints it when that is short, in exponent form
/// otherwise (`1e300`, not three hundred digits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let plain = self.0.to_string();
        if plain.len() <= 16 {
            f.write_str(&plain)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// Why a setting or a data vector was rejected: a closed set, one variant per kind of
/// check, so every crate can map each onto its own error without a catch-all.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Invalid {
    /// A scalar setting is out of its valid range.
    #[error("{name} must be {requirement}, got {}", Num(*value))]
    Setting {
        /// The setting's name (the paper's symbol where there is one, e.g. `N_b`).
        name: &'static str,
        /// The rule it breaks, e.g. `finite and > 0`.
        requirement: &'static str,
        /// The value given.
        value: f64,
    },
    /// An entry of a vector is NaN or infinite.
    #[error("{what}[{index}] is not finite ({})", Num(*value))]
    NotFinite {
        /// Which vector.
        what: &'static str,
        /// Index of the first bad entry.
        index: usize,
        /// The bad value.
        value: f64,
    },
    /// A vector has the wrong length.
    #[error("{what}: expected length {expected}, found {found}")]
    Length {
        /// What was measured.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length given.
        found: usize,
    },
}

/// Implements `From<`[`Invalid`]`>` for an error enum that spells the shared checks as its
/// own variants, given their names for a bad setting (`{ name, requirement, value }`), a
/// non-finite entry (`{ what, index, value }`) and a wrong length (`{ what, expected,
/// found }`): what [`Error`](crate::Error) does. Crates above `direx-core` nest [`Invalid`]
/// instead.
#[macro_export]
macro_rules! impl_from_invalid {
    ($error:ty, $setting:ident, $not_finite:ident, $length:ident) => {
        impl From<$crate::Invalid> for $error {
            fn from(e: $crate::Invalid) -> Self {
                match e {
                    $crate::Invalid::Setting {
                        name,
                        requirement,
                        value,
                    } => Self::$setting {
                        name,
                        requirement,
                        value,
                    },
                    $crate::Invalid::NotFinite { what, index, value } => {
                        Self::$not_finite { what, index, value }
                    }
                    $crate::Invalid::Length {
                        what,
                        expected,
                        found,
                    } => Self::$length {
                        what,
                        expected,
                        found,
                    },
                }
            }
        }
    };
}

/// `Ok(value)` when `value` is finite and > 0.
pub fn positive(name: &'static str, value: f64) -> Result<f64, Invalid> {
    require(
        name,
        "finite and > 0",
        value,
        value.is_finite() && value > 0.0,
    )
}

/// `Ok(value)` when `value` is finite and ≥ 0.
pub fn non_negative(name: &'static str, value: f64) -> Result<f64, Invalid> {
    require(
        name,
        "finite and >= 0",
        value,
        value.is_finite() && value >= 0.0,
    )
}

/// `Ok(value)` when `value` lies in (0, 1].
pub fn unit_interval(name: &'static str, value: f64) -> Result<f64, Invalid> {
    require(name, "in (0, 1]", value, value > 0.0 && value <= 1.0)
}

/// `Ok(value)` when `value` ≥ `min` (counts such as N_b, kernels, series).
pub fn at_least(name: &'static str, value: usize, min: usize) -> Result<usize, Invalid> {
    if value >= min {
        Ok(value)
    } else {
        Err(Invalid::Setting {
            name,
            requirement: match min {
                1 => ">= 1",
                2 => ">= 2",
                _ => ">= the minimum",
            },
            value: value as f64,
        })
    }
}

/// `Ok(value)` when `ok`, else the [`Invalid::Setting`] naming `requirement`.
pub fn require(
    name: &'static str,
    requirement: &'static str,
    value: f64,
    ok: bool,
) -> Result<f64, Invalid> {
    if ok {
        Ok(value)
    } else {
        Err(Invalid::Setting {
            name,
            requirement,
            value,
        })
    }
}

/// `Ok(())` when every entry of `values` is finite, else the first that is not.
pub fn finite(what: &'static str, values: &[f64]) -> Result<(), Invalid> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(Invalid::NotFinite {
            what,
            index,
            value: values[index],
        }),
    }
}

/// `Ok(())` when `found == expected`.
pub fn same_len(what: &'static str, expected: usize, found: usize) -> Result<(), Invalid> {
    if expected == found {
        Ok(())
    } else {
        Err(Invalid::Length {
            what,
            expected,
            found,
        })
    }
}

/// A configuration that is pure data, validated by [`check`](Check::check) into a
/// [`Valid`] wrapper that only a successful check can produce.
pub trait Check: Sized {
    /// The error a failed validation returns.
    type Error;

    /// Every rule the configuration must satisfy.
    fn validate(&self) -> Result<(), Self::Error>;

    /// The validated configuration.
    fn check(self) -> Result<Valid<Self>, Self::Error> {
        self.validate()?;
        Ok(Valid(self))
    }
}

/// A configuration that passed [`Check::check`]; read it through `Deref`.
#[derive(Clone, PartialEq)]
pub struct Valid<T>(T);

impl<T> Valid<T> {
    /// The configuration itself.
    pub fn into_inner(self) -> T {
        self.0
    }
}

impl<T> std::ops::Deref for Valid<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<T: fmt::Debug> fmt::Debug for Valid<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.0.fmt(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_check_names_what_it_rejects() {
        assert_eq!(positive("tau", 0.5), Ok(0.5));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                positive("tau", bad),
                Err(Invalid::Setting { name: "tau", .. })
            ));
        }
        assert_eq!(non_negative("k_u", 0.0), Ok(0.0));
        assert!(non_negative("k_u", -1e-9).is_err());
        assert_eq!(unit_interval("kappa", 1.0), Ok(1.0));
        assert!(unit_interval("kappa", 0.0).is_err() && unit_interval("kappa", 1.5).is_err());
        assert_eq!(at_least("N_b", 1, 1), Ok(1));
        assert!(
            at_least("N_b", 0, 1)
                .unwrap_err()
                .to_string()
                .contains("N_b must be >= 1")
        );
        let e = finite("theta", &[1.0, f64::NAN, f64::INFINITY]).unwrap_err();
        assert!(matches!(e, Invalid::NotFinite { index: 1, .. }));
        assert!(same_len("theta", 3, 3).is_ok());
        assert_eq!(
            same_len("theta", 3, 2).unwrap_err().to_string(),
            "theta: expected length 3, found 2"
        );
    }

    #[derive(Debug)]
    struct Window(f64);

    impl Check for Window {
        type Error = Invalid;
        fn validate(&self) -> Result<(), Invalid> {
            positive("width", self.0).map(|_| ())
        }
    }

    #[test]
    fn only_a_passing_check_yields_valid() {
        assert_eq!(Window(2.0).check().unwrap().into_inner().0, 2.0);
        assert!(Window(-2.0).check().is_err());
    }
}
