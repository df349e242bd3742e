//! The frame: `[type, {fields}, refnum?]`.

use serde_json::{Map, Value, json};

use super::ProtocolError;

/// One message.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub kind: String,
    pub fields: Map<String, Value>,
    pub refnum: Option<u64>,
}

impl Frame {
    pub fn new(kind: &str, fields: Value, refnum: Option<u64>) -> Self {
        let fields = match fields {
            Value::Object(m) => m,
            _ => Map::new(),
        };
        Frame {
            kind: kind.to_string(),
            fields,
            refnum,
        }
    }

    pub fn parse(text: &str) -> Result<Frame, ProtocolError> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| ProtocolError::Json(e.to_string()))?;
        let Value::Array(items) = v else {
            return Err(ProtocolError::Shape("not an array".into()));
        };
        if !(2..=3).contains(&items.len()) {
            return Err(ProtocolError::Shape(format!("{} elements", items.len())));
        }
        let kind = items[0]
            .as_str()
            .ok_or_else(|| ProtocolError::Shape("type is not a string".into()))?
            .to_string();
        let fields = match &items[1] {
            Value::Object(m) => m.clone(),
            _ => return Err(ProtocolError::Shape("fields are not an object".into())),
        };
        let refnum = match items.get(2) {
            None | Some(Value::Null) => None,
            Some(r) => Some(r.as_u64().ok_or_else(|| {
                ProtocolError::Shape("refnum is not a non-negative integer".into())
            })?),
        };
        Ok(Frame {
            kind,
            fields,
            refnum,
        })
    }

    pub fn to_text(&self) -> String {
        let mut a = vec![
            Value::String(self.kind.clone()),
            Value::Object(self.fields.clone()),
        ];
        if let Some(r) = self.refnum {
            a.push(json!(r));
        }
        Value::Array(a).to_string()
    }

    pub fn get(&self, k: &str) -> Option<&Value> {
        self.fields.get(k)
    }

    pub fn str(&self, k: &str) -> Option<&str> {
        self.fields.get(k).and_then(Value::as_str)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_keep_unknown_fields() {
        let t = r#"["action-status-changed",{"status":"running","info":"","extra":{"a":1}},5]"#;
        let f = Frame::parse(t).unwrap();
        assert_eq!(
            (f.kind.as_str(), f.refnum, f.str("status")),
            ("action-status-changed", Some(5), Some("running"))
        );
        assert_eq!(Frame::parse(&f.to_text()).unwrap(), f);
        assert!(f.to_text().contains("extra"));
        assert_eq!(Frame::parse(r#"["x",{}]"#).unwrap().refnum, None);
        for bad in [
            "{}",
            "[1,{}]",
            r#"["x",[],1]"#,
            r#"["x",{},-1]"#,
            "[",
            r#"["x"]"#,
        ] {
            assert!(Frame::parse(bad).is_err(), "{bad}");
        }
    }
}
