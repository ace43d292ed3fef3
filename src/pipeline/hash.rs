//! Content keys: SHA-256 over canonical bytes.
//!
//! Canonical form of a value is its JSON serialization with object keys sorted
//! (serde_json's map is a BTreeMap) and floats in shortest round-trip form, so
//! equal configurations give equal keys on every machine. `Debug` output is
//! never hashed.

use anyhow::{Context, Result};
use serde::Serialize;
use sha2::{Digest, Sha256};
use std::io::Read;
use std::path::Path;

/// Hex SHA-256 of bytes.
pub fn sha256_hex(bytes: &[u8]) -> String {
    hex::encode(Sha256::digest(bytes))
}

/// Hex SHA-256 of a file's content, streamed.
pub fn sha256_file(path: &Path) -> Result<String> {
    let mut f = std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = f.read(&mut buf).with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(hex::encode(h.finalize()))
}

/// Canonical JSON bytes of any serializable value (keys sorted).
pub fn canonical_json<T: Serialize>(value: &T) -> Result<Vec<u8>> {
    // Round-trip through `Value` so that struct field order never matters.
    let v = serde_json::to_value(value)?;
    Ok(serde_json::to_vec(&v)?)
}

/// Content key of a serializable description.
pub fn content_key<T: Serialize>(value: &T) -> Result<String> {
    Ok(sha256_hex(&canonical_json(value)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn key_ignores_field_order_but_not_values() {
        let a = json!({"a": 1, "b": [1.5, 2.0]});
        let b: serde_json::Value = serde_json::from_str(r#"{"b": [1.5, 2.0], "a": 1}"#).unwrap();
        assert_eq!(content_key(&a).unwrap(), content_key(&b).unwrap());
        let c = json!({"a": 1, "b": [1.5, 2.0000001]});
        assert_ne!(content_key(&a).unwrap(), content_key(&c).unwrap());
        assert_eq!(sha256_hex(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    }
}
