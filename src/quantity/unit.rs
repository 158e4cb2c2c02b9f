//! Units a DBC or a signal map states, and their conversion to SI.
//!
//! A DBC's unit string is free text: `rpm`, `1/min`, `U/min`, Volkswagen's
//! `Unit_MinutInver`, `km/h`, `kph`, `Unit_KiloMeterPerHour`… [`Unit::parse`]
//! knows the spellings of public DBCs (opendbc's 61 vehicles among them) and
//! gives a typed [`UnitError`] for the rest, so a map can state the unit
//! itself where the DBC gives none or one we do not know.
//!
//! Every unit is linear in SI (`si = value · factor`), and only units of one
//! [`Dimension`] convert into each other; rotational and road speed convert
//! only through a radius, which the caller supplies for the quantities that
//! roll on a tyre ([`super::Quantity::rolls`]).

/// What kind of physical thing a value is; the SI unit follows from it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Dimension {
    /// rad/s.
    AngularSpeed,
    /// m/s.
    LinearSpeed,
    /// N·m.
    Torque,
    /// %, a share of something (throttle, torque of a reference).
    Ratio,
    /// s.
    Time,
    /// J.
    Energy,
    /// A plain number: a state, a count, a gear.
    Number,
}

impl Dimension {
    /// The SI unit's symbol, for messages.
    pub const fn si(self) -> &'static str {
        match self {
            Self::AngularSpeed => "rad/s",
            Self::LinearSpeed => "m/s",
            Self::Torque => "N·m",
            Self::Ratio => "%",
            Self::Time => "s",
            Self::Energy => "J",
            Self::Number => "(none)",
        }
    }
}

/// A unit the node can convert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Unit {
    /// Revolutions per minute.
    Rpm,
    /// Radians per second.
    RadPerS,
    /// Kilometres per hour.
    KmH,
    /// Metres per second.
    MPerS,
    /// Millimetres per second.
    MmPerS,
    /// Miles per hour.
    Mph,
    /// Newton metres.
    Nm,
    /// Per cent.
    Percent,
    /// A ratio as a fraction of the whole (1 = 100 %), as pedal positions
    /// `[0|1]` often are; a map states it (`unit = "fraction"`): the DBC's
    /// empty unit stays a plain number.
    Fraction,
    /// Seconds.
    S,
    /// Milliseconds.
    Ms,
    /// Microseconds.
    Us,
    /// Joules.
    J,
    /// Millijoules.
    MJ,
    /// Microjoules.
    UJ,
    /// No unit: a plain number (states, counts, gears).
    One,
}

/// Why a unit string or a conversion is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UnitError {
    /// A unit string this table does not know.
    #[error("unknown unit {0:?}; state the unit in the map (`unit = \"rpm\"`): one of {known}", known = Unit::KNOWN)]
    Unknown(String),
    /// A conversion between dimensions that needs something the node does not have.
    #[error("cannot convert {from} to {to}{hint}")]
    Incompatible {
        /// The quantity's SI unit.
        from: &'static str,
        /// The signal's unit.
        to: &'static str,
        /// Why not, when there is more to say.
        hint: &'static str,
    },
}

impl Unit {
    /// The spellings [`Unit::parse`] accepts, for messages.
    pub const KNOWN: &'static str =
        "rpm, rad/s, km/h, m/s, mm/s, mph, Nm, %, fraction, s, ms, us, J, mJ, uJ, \
         or empty for a plain number (aliases: 1/min, U/min, Unit_MinutInver, kph, kmh, \
         Unit_KiloMeterPerHour, Unit_MeterPerSecon, N.m, N·m, Unit_NewtoMeter, Unit_PerCent, \
         Unit_Secon, Unit_MilliSecon, Unit_MicroSecon, µs, J, Unit_Joule)";

    /// The unit a DBC or map string names; surrounding blanks and case of the
    /// plain symbols do not matter.
    pub fn parse(text: &str) -> Result<Self, UnitError> {
        let t = text.trim();
        let lower = t.to_ascii_lowercase();
        let unit = match lower.as_str() {
            "" | "-" | "1" | "unit_none" | "counts" | "count" | "bit" | "state" | "gear" => {
                Self::One
            }
            "rpm" | "1/min" | "u/min" | "min-1" | "min^-1" | "unit_minutinver" | "rev/min" => {
                Self::Rpm
            }
            "rad/s" | "rad/sec" | "unit_radiaperseco" | "unit_radianpersecon" => Self::RadPerS,
            "km/h"
            | "kph"
            | "kmh"
            | "km/hr"
            | "kmph"
            | "unit_kilometerperhour"
            | "unit_kilometeperhour" => Self::KmH,
            "m/s" | "m/sec" | "unit_meterpersecon" | "mps" => Self::MPerS,
            "mm/s" => Self::MmPerS,
            "mph" => Self::Mph,
            "nm" | "n.m" | "n·m" | "n*m" | "n-m" | "unit_newtometer" | "unit_newtometre" => {
                Self::Nm
            }
            "%" | "pct" | "percent" | "unit_percent" | "unit_perce" => Self::Percent,
            "fraction" | "ratio" => Self::Fraction,
            "s" | "sec" | "unit_secon" | "unit_second" => Self::S,
            "ms" | "msec" | "unit_millisecon" => Self::Ms,
            "us" | "µs" | "μs" | "usec" | "unit_microsecon" => Self::Us,
            "j" | "unit_joule" => Self::J,
            "mj" if t == "mJ" => Self::MJ,
            "uj" | "µj" | "μj" => Self::UJ,
            _ => return Err(UnitError::Unknown(t.to_owned())),
        };
        Ok(unit)
    }

    /// Its dimension.
    pub const fn dimension(self) -> Dimension {
        match self {
            Self::Rpm | Self::RadPerS => Dimension::AngularSpeed,
            Self::KmH | Self::MPerS | Self::MmPerS | Self::Mph => Dimension::LinearSpeed,
            Self::Nm => Dimension::Torque,
            Self::Percent | Self::Fraction => Dimension::Ratio,
            Self::S | Self::Ms | Self::Us => Dimension::Time,
            Self::J | Self::MJ | Self::UJ => Dimension::Energy,
            Self::One => Dimension::Number,
        }
    }

    /// SI per unit: `si = value · factor`.
    pub const fn si_factor(self) -> f64 {
        match self {
            Self::Rpm => std::f64::consts::PI / 30.0,
            Self::KmH => 1.0 / 3.6,
            Self::MmPerS => 1e-3,
            Self::Mph => 0.447_04,
            Self::Fraction => 100.0,
            Self::Ms => 1e-3,
            Self::Us => 1e-6,
            Self::MJ => 1e-3,
            Self::UJ => 1e-6,
            Self::RadPerS
            | Self::MPerS
            | Self::Nm
            | Self::Percent
            | Self::S
            | Self::J
            | Self::One => 1.0,
        }
    }

    /// Its symbol.
    pub const fn symbol(self) -> &'static str {
        match self {
            Self::Rpm => "rpm",
            Self::RadPerS => "rad/s",
            Self::KmH => "km/h",
            Self::MPerS => "m/s",
            Self::MmPerS => "mm/s",
            Self::Mph => "mph",
            Self::Nm => "N·m",
            Self::Percent => "%",
            Self::Fraction => "fraction",
            Self::S => "s",
            Self::Ms => "ms",
            Self::Us => "µs",
            Self::J => "J",
            Self::MJ => "mJ",
            Self::UJ => "µJ",
            Self::One => "(none)",
        }
    }

    /// The factor that takes an SI value of `dimension` into this unit
    /// (`value = si · factor`). `radius_m` is the tyre radius for a quantity
    /// that rolls; without it, rotational and road speed do not convert.
    pub fn from_si(self, dimension: Dimension, radius_m: Option<f64>) -> Result<f64, UnitError> {
        let to = self.dimension();
        let per_si = 1.0 / self.si_factor();
        match (dimension, to) {
            (a, b) if a == b => Ok(per_si),
            (Dimension::AngularSpeed, Dimension::LinearSpeed) => match radius_m {
                Some(r) => Ok(r * per_si),
                None => Err(self.incompatible(
                    dimension,
                    " without a radius (only wheel speeds roll on a tyre)",
                )),
            },
            (Dimension::LinearSpeed, Dimension::AngularSpeed) => match radius_m {
                Some(r) => Ok(per_si / r),
                None => Err(self.incompatible(
                    dimension,
                    " without a radius (only wheel speeds roll on a tyre)",
                )),
            },
            _ => Err(self.incompatible(dimension, "")),
        }
    }

    fn incompatible(self, from: Dimension, hint: &'static str) -> UnitError {
        UnitError::Incompatible {
            from: from.si(),
            to: self.symbol(),
            hint,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn public_dbc_spellings_parse() {
        assert_eq!(Unit::parse("Unit_MinutInver"), Ok(Unit::Rpm));
        assert_eq!(Unit::parse(" kph "), Ok(Unit::KmH));
        assert_eq!(Unit::parse("Unit_KiloMeterPerHour"), Ok(Unit::KmH));
        assert_eq!(Unit::parse("Unit_NewtoMeter"), Ok(Unit::Nm));
        assert_eq!(Unit::parse("mJ"), Ok(Unit::MJ));
        assert_eq!(Unit::parse(""), Ok(Unit::One));
        assert!(matches!(
            Unit::parse("furlong/fortnight"),
            Err(UnitError::Unknown(_))
        ));
    }

    #[test]
    fn conversions_go_through_si() {
        let rpm = Unit::Rpm.from_si(Dimension::AngularSpeed, None).unwrap();
        assert!((100.0 * rpm - 954.929_658_551_372).abs() < 1e-9);
        let kmh = Unit::KmH.from_si(Dimension::LinearSpeed, None).unwrap();
        assert!((10.0 * kmh - 36.0).abs() < 1e-12);
        // A wheel at 10 rad/s on a 0.3 m tyre rolls at 3 m/s = 10.8 km/h.
        let wheel = Unit::KmH
            .from_si(Dimension::AngularSpeed, Some(0.3))
            .unwrap();
        assert!((10.0 * wheel - 10.8).abs() < 1e-12);
        assert!(Unit::KmH.from_si(Dimension::AngularSpeed, None).is_err());
        assert!(Unit::Nm
            .from_si(Dimension::AngularSpeed, Some(0.3))
            .is_err());
        // A pedal at 40 % is 0.4 of the whole.
        let f = Unit::parse("fraction")
            .unwrap()
            .from_si(Dimension::Ratio, None)
            .unwrap();
        assert!((40.0 * f - 0.4).abs() < 1e-15);
        let us = Unit::Us.from_si(Dimension::Time, None).unwrap();
        assert!((1e-3 * us - 1000.0).abs() < 1e-9);
    }
}
