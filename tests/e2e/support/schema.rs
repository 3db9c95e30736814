//! The daemon's JSON Schemas (`crates/api/schema/`), compiled, and a validator every
//! published sample goes through.

use serde_json::Value;

/// The compiled pose schema.
pub struct PoseSchema(Schema);

impl PoseSchema {
    /// Loads and compiles the schema; panics with the reason if it is missing or not a schema.
    pub fn load() -> Self {
        PoseSchema(Schema::load("pose.schema.json"))
    }

    /// Parses `payload` as JSON and validates it; the error lists every violation.
    pub fn check(&self, payload: &[u8]) -> Result<Value, String> {
        self.0.check(payload)
    }
}

/// A compiled JSON Schema of `crates/api/schema/` (any sample kind).
pub struct Schema {
    name: String,
    validator: jsonschema::Validator,
}

impl Schema {
    /// Loads and compiles `crates/api/schema/<file>`; panics with the reason if it is
    /// missing or not a schema.
    pub fn load(file: &str) -> Self {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../api/schema")
            .join(file);
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
        let schema: Value = serde_json::from_str(&text)
            .unwrap_or_else(|e| panic!("{} is not JSON: {e}", path.display()));
        let validator = jsonschema::validator_for(&schema)
            .unwrap_or_else(|e| panic!("{} is not a valid JSON Schema: {e}", path.display()));
        Schema {
            name: file.to_owned(),
            validator,
        }
    }

    /// Parses `payload` as JSON and validates it; the error names the schema and lists every
    /// violation.
    pub fn check(&self, payload: &[u8]) -> Result<Value, String> {
        let value: Value = serde_json::from_slice(payload).map_err(|e| {
            format!(
                "not JSON ({e}): {}",
                String::from_utf8_lossy(&payload[..payload.len().min(200)])
            )
        })?;
        let errors: Vec<String> = self
            .validator
            .iter_errors(&value)
            .map(|e| format!("{} at {}", e, e.instance_path))
            .collect();
        if errors.is_empty() {
            Ok(value)
        } else {
            Err(format!("{}: {}: {}", self.name, errors.join("; "), value))
        }
    }
}
