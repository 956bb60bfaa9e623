//! Comma-separated number arguments: a pose `x,y,z,rx,ry,rz`, a joint list, a point. Each
//! value is checked (a number, finite) and the count when one is expected, and a refusal
//! names the argument and the value.

use core::fmt;

/// What a pose argument holds, for its count message.
pub const POSE_MEANING: &str = "x,y,z in mm, rx,ry,rz in degrees";

/// Why a number list was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NumbersError {
    /// Value `index` (from 1) is not a number.
    NotANumber {
        /// The argument, e.g. `--deg`.
        arg: String,
        /// From 1.
        index: usize,
        /// The text given.
        item: String,
    },
    /// Value `index` (from 1) is a number but not finite (NaN, inf).
    NotFinite {
        /// The argument.
        arg: String,
        /// From 1.
        index: usize,
        /// The text given.
        item: String,
    },
    /// Not the expected count.
    Count {
        /// The argument.
        arg: String,
        /// How many were expected.
        expected: usize,
        /// What they are, e.g. "one per robot joint".
        meaning: String,
        /// How many were given.
        got: usize,
    },
}

impl fmt::Display for NumbersError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NumbersError::NotANumber { arg, index, item } => {
                write!(f, "{arg}: value {index} `{item}` is not a number")
            }
            NumbersError::NotFinite { arg, index, item } => {
                write!(f, "{arg}: value {index} is not finite ({item})")
            }
            NumbersError::Count {
                arg,
                expected,
                meaning,
                got,
            } => write!(
                f,
                "{arg}: expected {expected} comma-separated values ({meaning}), got {got}"
            ),
        }
    }
}

impl std::error::Error for NumbersError {}

/// The finite numbers of `text`, comma-separated (spaces around each allowed), given to
/// argument `arg`.
pub fn numbers(arg: &str, text: &str) -> Result<Vec<f64>, NumbersError> {
    text.split(',')
        .enumerate()
        .map(|(i, item)| {
            let item = item.trim();
            let bad = |item: &str| (arg.to_owned(), i + 1, item.to_owned());
            let v: f64 = item.parse().map_err(|_| {
                let (arg, index, item) = bad(item);
                NumbersError::NotANumber { arg, index, item }
            })?;
            if !v.is_finite() {
                let (arg, index, item) = bad(item);
                return Err(NumbersError::NotFinite { arg, index, item });
            }
            Ok(v)
        })
        .collect()
}

/// Exactly `n` finite numbers (`meaning` says what they are) for argument `arg`.
pub fn numbers_n(arg: &str, text: &str, n: usize, meaning: &str) -> Result<Vec<f64>, NumbersError> {
    let v = numbers(arg, text)?;
    if v.len() != n {
        return Err(NumbersError::Count {
            arg: arg.to_owned(),
            expected: n,
            meaning: meaning.to_owned(),
            got: v.len(),
        });
    }
    Ok(v)
}

/// A pose argument `x,y,z,rx,ry,rz` (mm, degrees): its translation and its rotation angles.
pub fn pose(arg: &str, text: &str) -> Result<([f64; 3], [f64; 3]), NumbersError> {
    let v = numbers_n(arg, text, 6, POSE_MEANING)?;
    Ok(([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
}

/// A point argument `x,y,z` (mm).
pub fn point(arg: &str, text: &str) -> Result<[f64; 3], NumbersError> {
    let v = numbers_n(arg, text, 3, "x,y,z in mm")?;
    Ok([v[0], v[1], v[2]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_are_checked() {
        assert_eq!(numbers("--deg", "1, -2.5,3").unwrap(), vec![1.0, -2.5, 3.0]);
        let e = numbers_n("--deg", "1,2", 3, "one per robot joint").unwrap_err();
        assert_eq!(
            e.to_string(),
            "--deg: expected 3 comma-separated values (one per robot joint), got 2"
        );
        let e = numbers("--deg", "1,x,3").unwrap_err();
        assert_eq!(e.to_string(), "--deg: value 2 `x` is not a number");
        let e = numbers("--pose", "1,NaN").unwrap_err();
        assert_eq!(e.to_string(), "--pose: value 2 is not finite (NaN)");
        let e = numbers("--pose", "1,,2").unwrap_err();
        assert_eq!(e.to_string(), "--pose: value 2 `` is not a number");
        assert!(matches!(
            numbers("--pose", "inf").unwrap_err(),
            NumbersError::NotFinite { index: 1, .. }
        ));
        assert!(
            numbers("--pose", "").is_err(),
            "an empty list is one empty value"
        );
    }

    #[test]
    fn poses_and_points() {
        assert_eq!(
            pose("--true-T-D0-M0", "1000, 20,30,0.5,-1,90").unwrap(),
            ([1000.0, 20.0, 30.0], [0.5, -1.0, 90.0])
        );
        let e = pose("--true-T-D0-M0", "1,2,3,4,5").unwrap_err();
        assert_eq!(
            e.to_string(),
            "--true-T-D0-M0: expected 6 comma-separated values (x,y,z in mm, rx,ry,rz in degrees), got 5"
        );
        assert_eq!(point("--pivot-about", "1,2,3").unwrap(), [1.0, 2.0, 3.0]);
        assert!(point("--pivot-about", "1,2").is_err());
    }
}
