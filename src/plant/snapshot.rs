//! Snapshots of the plant's dynamic state: a value turned into bytes and
//! back exactly, so that stepping on after a restore is bit-identical to
//! stepping on without one (what an FMU's `fmi3SerializeFMUState` and
//! `fmi3DeserializeFMUState` promise).
//!
//! What enters [`to_bytes`] is any serde value; the plant's are
//! [`crate::plant::drivetrain::Drivetrain`] (its steppers with their prepared
//! matrices, the gearbox and the shift under way),
//! [`crate::plant::clunk::ClunkDetector`],
//! [`crate::plant::manoeuvre::ManoeuvreTracker`] and
//! [`crate::offline::sim::mesh_order::MeshOrderTracker`]. Each is written
//! whole, prepared tables included: picking the fields that change would save
//! bytes, but one field missed would break the bit-identity silently. What
//! leaves [`from_bytes`] is the same value, or a [`SnapshotError`].
//!
//! The body is [postcard](https://docs.rs/postcard): compact, and exact, an
//! `f64` written as its bits (NaN payloads and infinities survive, which
//! JSON would lose). In front of it is a header, [`MAGIC`] and
//! [`FORMAT_VERSION`] (little-endian `u16`), so that a foreign or truncated
//! blob is a typed error instead of a value decoded from garbage.
//!
//! A snapshot belongs to the build that wrote it: postcard carries no field
//! names, so any change to a field of a type inside one changes the format,
//! and [`FORMAT_VERSION`] must then be raised. A snapshot taken where the
//! fused AVX2 + FMA step ran does not restore on a CPU without it (a
//! malformed body): the stepper would run instructions the CPU lacks, and
//! falling back to the scalar step would change the arithmetic.
//!
//! Neither call belongs in the real-time loop: both allocate (the buffer, the
//! restored value's vectors). [`write_into`] reuses one buffer for repeated
//! snapshots.

/// The first bytes of every snapshot.
pub const MAGIC: [u8; 6] = *b"DLSNAP";

/// The layout of the body; raised whenever a field of a snapshotted type changes.
pub const FORMAT_VERSION: u16 = 2;

/// Bytes of the header: [`MAGIC`], then [`FORMAT_VERSION`].
pub const HEADER_LEN: usize = MAGIC.len() + 2;

/// Errors while writing or reading a snapshot.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// Shorter than the header: a blob cut before its body began.
    #[error("a snapshot of {len} bytes is shorter than its {HEADER_LEN}-byte header")]
    Truncated {
        /// Bytes given.
        len: usize,
    },
    /// The blob does not start with [`MAGIC`]: not a snapshot.
    #[error("not a driveline-hil snapshot (the first bytes are not `DLSNAP`)")]
    WrongMagic,
    /// A snapshot of another format version (another build's layout).
    #[error("snapshot format version {found}; this build reads version {expected}")]
    WrongVersion {
        /// The version in the blob.
        found: u16,
        /// [`FORMAT_VERSION`].
        expected: u16,
    },
    /// The body does not decode as the type asked for: truncated, corrupted,
    /// of another type, or needing the fused step on a CPU without it.
    #[error("malformed snapshot body: {0}")]
    Malformed(#[source] postcard::Error),
    /// The body decoded with bytes left over: of another type, or two blobs run together.
    #[error("malformed snapshot body: {0} bytes left over after the value")]
    TrailingBytes(usize),
    /// The value could not be written (a type postcard cannot encode).
    #[error("cannot encode the snapshot: {0}")]
    Encode(#[source] postcard::Error),
}

/// `value` as a snapshot: the header, then its postcard body.
pub fn to_bytes<T: serde::Serialize>(value: &T) -> Result<Vec<u8>, SnapshotError> {
    let mut out = Vec::new();
    write_into(value, &mut out)?;
    Ok(out)
}

/// [`to_bytes`] into `out`, replacing what it held and keeping its capacity
/// (an FMU that snapshots often reuses one buffer).
pub fn write_into<T: serde::Serialize>(value: &T, out: &mut Vec<u8>) -> Result<(), SnapshotError> {
    out.clear();
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    if let Err(e) = postcard::to_io(value, &mut *out) {
        // No half-written snapshot to mistake for one.
        out.clear();
        return Err(SnapshotError::Encode(e));
    }
    Ok(())
}

/// The value of a snapshot written by [`to_bytes`], checked header first.
pub fn from_bytes<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, SnapshotError> {
    let Some((header, body)) = bytes.split_at_checked(HEADER_LEN) else {
        // Too short for a version, but say so only once the magic matches.
        return Err(
            if MAGIC.starts_with(&bytes[..bytes.len().min(MAGIC.len())]) {
                SnapshotError::Truncated { len: bytes.len() }
            } else {
                SnapshotError::WrongMagic
            },
        );
    };
    let (magic, version) = header.split_at(MAGIC.len());
    if magic != MAGIC {
        return Err(SnapshotError::WrongMagic);
    }
    let found = u16::from_le_bytes([version[0], version[1]]);
    if found != FORMAT_VERSION {
        return Err(SnapshotError::WrongVersion {
            found,
            expected: FORMAT_VERSION,
        });
    }
    let (value, rest) = postcard::take_from_bytes(body).map_err(SnapshotError::Malformed)?;
    if !rest.is_empty() {
        return Err(SnapshotError::TrailingBytes(rest.len()));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Non-finite values and signed zeros come back as the same bits.
    #[test]
    fn floats_round_trip_bit_for_bit() {
        let nan_payload = f64::from_bits(0x7ff8_0000_dead_beef);
        let v = vec![
            f64::NAN,
            nan_payload,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -0.0,
            f64::MIN_POSITIVE / 2.0,
        ];
        let back: Vec<f64> = from_bytes(&to_bytes(&v).unwrap()).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back), bits(&v));
    }

    #[test]
    fn header_is_checked_before_the_body() {
        let good = to_bytes(&42u32).unwrap();
        assert_eq!(&good[..MAGIC.len()], &MAGIC);
        let mut newer = good.clone();
        newer[MAGIC.len()..HEADER_LEN].copy_from_slice(&(FORMAT_VERSION + 1).to_le_bytes());
        assert!(matches!(
            from_bytes::<u32>(&newer),
            Err(SnapshotError::WrongVersion { found, expected })
                if found == FORMAT_VERSION + 1 && expected == FORMAT_VERSION
        ));
        assert!(matches!(
            from_bytes::<u32>(&good[..3]),
            Err(SnapshotError::Truncated { len: 3 })
        ));
        assert!(matches!(
            from_bytes::<u32>(b"JSON"),
            Err(SnapshotError::WrongMagic)
        ));
        assert!(matches!(
            from_bytes::<u32>(&good[..HEADER_LEN]),
            Err(SnapshotError::Malformed(
                postcard::Error::DeserializeUnexpectedEnd
            ))
        ));
        let mut longer = good.clone();
        longer.push(0);
        assert!(matches!(
            from_bytes::<u32>(&longer),
            Err(SnapshotError::TrailingBytes(1))
        ));
    }

    #[test]
    fn write_into_replaces_the_buffer() {
        let mut buf = to_bytes(&vec![1.0f64; 100]).unwrap();
        let cap = buf.capacity();
        write_into(&7u8, &mut buf).unwrap();
        assert_eq!(buf.capacity(), cap);
        assert_eq!(from_bytes::<u8>(&buf).unwrap(), 7);
    }
}
