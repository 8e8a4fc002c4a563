//! JSON channels whose schema is generated from the Rust type (schemars),
//! in the subset of JSON Schema that Foxglove's reader turns into message
//! paths: every object `"type": "object"` with `properties`, one `type` per
//! field (no `["integer", "null"]`), no `$ref`, `oneOf` only of numbers.
//!
//! schemars' schema is rewritten into that subset, and values are reshaped
//! to match, by the same walk over the same schema:
//! - `Option<T>`: the field's schema is `T`'s; `None` leaves the field out.
//! - enums of unit variants (strings): `{"type": "string", "enum": [...]}`.
//! - enums with data (`{"MoveTo": {"slot": 6}}` or `"GetInfo"`): an object
//!   with `variant` (the name) and one optional field per data variant, so
//!   `{"variant": "MoveTo", "MoveTo": {"slot": 6}}` and `{"variant": "GetInfo"}`.
//! - internally tagged enums (`{"event": "lost", "reason": ...}`): one object
//!   with every variant's fields, the tag an enum of the variant names.
//!
//! [`unshape`] undoes [`shape`], so typed readers (replay) get serde's own
//! form back.

use std::marker::PhantomData;

use schemars::JsonSchema;
use serde::Serialize;
use serde_json::{json, Map, Value};

/// Name of the field holding the variant of a data-carrying enum.
pub const VARIANT: &str = "variant";

/// schemars' schema of `T`, subschemas inlined (Foxglove resolves no `$ref`).
pub fn schemars_schema<T: JsonSchema>() -> Value {
    schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<T>()
        .to_value()
}

/// A typed JSON channel: its Foxglove-shaped schema, and whether values need
/// reshaping (they do not when the type has no `Option` and no data enum;
/// then messages are serialised straight from the struct).
pub struct JsonType<T> {
    /// Schema name (e.g. `sledge.Telemetry`), also the schema's `title`.
    pub name: String,
    /// The schema written to the file.
    pub schema: Value,
    /// schemars' schema, which [`shape`] walks.
    source: Value,
    direct: bool,
    _t: PhantomData<fn(&T)>,
}

impl<T: Serialize + JsonSchema> JsonType<T> {
    pub fn new(name: &str) -> Self {
        let source = schemars_schema::<T>();
        let mut schema = foxglove_schema(&source);
        if let Some(o) = schema.as_object_mut() {
            o.insert("title".into(), Value::String(name.into()));
        }
        let direct = !needs_shape(&source);
        JsonType {
            name: name.into(),
            schema,
            source,
            direct,
            _t: PhantomData,
        }
    }

    /// The message as it goes into the file, appended to `out`.
    pub fn encode(&self, msg: &T, out: &mut Vec<u8>) -> Result<(), serde_json::Error> {
        if self.direct {
            serde_json::to_writer(&mut *out, msg)
        } else {
            let v = shape(serde_json::to_value(msg)?, &self.source).unwrap_or(Value::Null);
            serde_json::to_writer(&mut *out, &v)
        }
    }

    /// Undoes the reshaping of a recorded message (for typed readers).
    pub fn unshape(&self, v: Value) -> Value {
        unshape(v, &self.source)
    }
}

fn alternatives(s: &Value) -> Option<&Vec<Value>> {
    s.get("oneOf")
        .or_else(|| s.get("anyOf"))
        .and_then(Value::as_array)
}

fn is_null_schema(s: &Value) -> bool {
    s.get("type").and_then(Value::as_str) == Some("null")
}

/// `Option<T>`: the non-null part of the schema, if `s` is nullable.
fn non_null(s: &Value) -> Option<Value> {
    if let Some(types) = s.get("type").and_then(Value::as_array) {
        let rest: Vec<&Value> = types
            .iter()
            .filter(|t| t.as_str() != Some("null"))
            .collect();
        if rest.len() < types.len() {
            let mut o = s.as_object().cloned().unwrap_or_default();
            match rest.as_slice() {
                [one] => o.insert("type".into(), (*one).clone()),
                _ => o.insert(
                    "type".into(),
                    Value::Array(rest.into_iter().cloned().collect()),
                ),
            };
            return Some(Value::Object(o));
        }
    }
    let alts = alternatives(s)?;
    if !alts.iter().any(is_null_schema) {
        return None;
    }
    let rest: Vec<&Value> = alts.iter().filter(|a| !is_null_schema(a)).collect();
    match rest.as_slice() {
        [one] => {
            // Keep the outer description.
            let mut inner = (*one).clone();
            if let (Some(d), Some(o)) = (s.get("description"), inner.as_object_mut()) {
                o.entry("description").or_insert(d.clone());
            }
            Some(inner)
        }
        _ => {
            let mut o = s.as_object().cloned().unwrap_or_default();
            o.remove("anyOf");
            o.insert(
                "oneOf".into(),
                Value::Array(rest.into_iter().cloned().collect()),
            );
            Some(Value::Object(o))
        }
    }
}

/// The string values an alternative allows, if it is a string constant/enum.
fn string_values(a: &Value) -> Option<Vec<Value>> {
    if let Some(c) = a.get("const").filter(|c| c.is_string()) {
        return Some(vec![c.clone()]);
    }
    if a.get("type").and_then(Value::as_str) == Some("string") {
        return a.get("enum").and_then(Value::as_array).cloned();
    }
    None
}

/// `{"V": payload}` alternative of an externally tagged enum: (V, payload schema).
fn external_variant(a: &Value) -> Option<(&str, &Value)> {
    let props = a.get("properties")?.as_object()?;
    let required = a.get("required")?.as_array()?;
    if props.len() != 1 || required.len() != 1 {
        return None;
    }
    let (name, payload) = props.iter().next()?;
    (required[0].as_str() == Some(name)).then_some((name.as_str(), payload))
}

enum EnumShape<'a> {
    Strings(Vec<Value>),
    /// Unit variant names, data variants (name, payload schema).
    External(Vec<Value>, Vec<(&'a str, &'a Value)>),
    /// Objects to merge (internally tagged).
    Merged(&'a [Value]),
}

fn enum_shape(alts: &[Value]) -> EnumShape<'_> {
    let mut strings = Vec::new();
    let mut data = Vec::new();
    let mut all_external = true;
    for a in alts {
        if let Some(v) = string_values(a) {
            strings.extend(v);
        } else if let Some(d) = external_variant(a) {
            data.push(d);
        } else {
            all_external = false;
        }
    }
    if data.is_empty() && all_external {
        EnumShape::Strings(strings)
    } else if all_external {
        EnumShape::External(strings, data)
    } else {
        EnumShape::Merged(alts)
    }
}

fn described(mut o: Map<String, Value>, from: &Value) -> Value {
    for k in ["description", "title"] {
        if let Some(v) = from.get(k) {
            o.entry(k).or_insert(v.clone());
        }
    }
    Value::Object(o)
}

/// schemars' schema rewritten into the subset Foxglove reads.
pub fn foxglove_schema(s: &Value) -> Value {
    if let Some(inner) = non_null(s) {
        return foxglove_schema(&inner);
    }
    if let Some(alts) = alternatives(s) {
        return match enum_shape(alts) {
            EnumShape::Strings(values) => described(
                Map::from_iter([
                    ("type".to_string(), json!("string")),
                    ("enum".to_string(), Value::Array(values)),
                ]),
                s,
            ),
            EnumShape::External(units, data) => {
                let mut names = units;
                let mut props = Map::new();
                for (name, payload) in &data {
                    names.push(Value::String(name.to_string()));
                    props.insert(name.to_string(), foxglove_schema(payload));
                }
                props.insert(
                    VARIANT.into(),
                    json!({"type": "string", "enum": names, "description": "which variant; its data is in the field of that name"}),
                );
                described(
                    Map::from_iter([
                        ("type".to_string(), json!("object")),
                        ("properties".to_string(), Value::Object(props)),
                        ("required".to_string(), json!([VARIANT])),
                    ]),
                    s,
                )
            }
            EnumShape::Merged(alts) => {
                let mut props = Map::<String, Value>::new();
                let mut tags = Map::<String, Value>::new();
                let mut required: Option<Vec<Value>> = None;
                for a in alts {
                    let a = foxglove_schema(a);
                    for (k, v) in a
                        .get("properties")
                        .and_then(Value::as_object)
                        .into_iter()
                        .flatten()
                    {
                        if let Some(c) = v.get("const").or_else(|| v.get("enum")) {
                            let e = tags.entry(k.clone()).or_insert(json!([]));
                            if let (Some(list), Some(c)) = (e.as_array_mut(), Some(c)) {
                                match c {
                                    Value::Array(cs) => list.extend(cs.iter().cloned()),
                                    c => list.push(c.clone()),
                                }
                            }
                        } else {
                            props.entry(k.clone()).or_insert(v.clone());
                        }
                    }
                    let req = a
                        .get("required")
                        .and_then(Value::as_array)
                        .cloned()
                        .unwrap_or_default();
                    required = Some(match required {
                        None => req,
                        Some(r) => r.into_iter().filter(|x| req.contains(x)).collect(),
                    });
                }
                for (k, values) in tags {
                    props.insert(k, json!({"type": "string", "enum": values}));
                }
                described(
                    Map::from_iter([
                        ("type".to_string(), json!("object")),
                        ("properties".to_string(), Value::Object(props)),
                        (
                            "required".to_string(),
                            Value::Array(required.unwrap_or_default()),
                        ),
                    ]),
                    s,
                )
            }
        };
    }
    let Some(o) = s.as_object() else {
        return s.clone();
    };
    let mut out = Map::new();
    let nullable: Vec<&String> = o
        .get("properties")
        .and_then(Value::as_object)
        .map(|p| {
            p.iter()
                .filter(|(_, v)| non_null(v).is_some())
                .map(|(k, _)| k)
                .collect()
        })
        .unwrap_or_default();
    for (k, v) in o {
        let v = match k.as_str() {
            "properties" => Value::Object(
                v.as_object()
                    .into_iter()
                    .flatten()
                    .map(|(name, p)| (name.clone(), foxglove_schema(p)))
                    .collect(),
            ),
            "items" => foxglove_schema(v),
            // A missing field is how `None` is written.
            "required" => Value::Array(
                v.as_array()
                    .into_iter()
                    .flatten()
                    .filter(|r| !nullable.iter().any(|n| r.as_str() == Some(n.as_str())))
                    .cloned()
                    .collect(),
            ),
            _ => v.clone(),
        };
        out.insert(k.clone(), v);
    }
    // An object with no declared fields still needs `properties`.
    if out.get("type").and_then(Value::as_str) == Some("object") {
        out.entry("properties").or_insert(json!({}));
    }
    Value::Object(out)
}

/// Whether values of this schema differ from serde's own JSON in the
/// Foxglove shape (an `Option` or a data enum somewhere).
fn needs_shape(s: &Value) -> bool {
    if non_null(s).is_some() {
        return true;
    }
    if let Some(alts) = alternatives(s) {
        return match enum_shape(alts) {
            EnumShape::Strings(_) => false,
            EnumShape::External(..) => true,
            EnumShape::Merged(alts) => alts.iter().any(needs_shape),
        };
    }
    let props = s.get("properties").and_then(Value::as_object);
    props.into_iter().flatten().any(|(_, p)| needs_shape(p))
        || s.get("items").is_some_and(needs_shape)
}

/// serde's JSON of a value → the Foxglove shape of [`foxglove_schema`].
/// `None` for a `null` that is left out.
pub fn shape(v: Value, s: &Value) -> Option<Value> {
    if let Some(inner) = non_null(s) {
        return if v.is_null() { None } else { shape(v, &inner) };
    }
    if let Some(alts) = alternatives(s) {
        return Some(match enum_shape(alts) {
            EnumShape::Strings(_) => v,
            EnumShape::External(_, data) => match v {
                Value::String(name) => json!({ VARIANT: name }),
                Value::Object(o) if o.len() == 1 => {
                    let (name, payload) = o.into_iter().next().unwrap_or_default();
                    let payload_schema = data.iter().find(|(n, _)| *n == name).map(|(_, p)| *p);
                    let payload = match payload_schema {
                        Some(ps) => shape(payload, ps).unwrap_or(Value::Null),
                        None => payload,
                    };
                    let mut out = Map::new();
                    out.insert(VARIANT.into(), Value::String(name.clone()));
                    out.insert(name, payload);
                    Value::Object(out)
                }
                other => other,
            },
            EnumShape::Merged(alts) => {
                // Reshape with the alternative whose tag constants match.
                let alt = alts.iter().find(|a| tags_match(&v, a));
                match alt {
                    Some(a) => shape(v, a).unwrap_or(Value::Null),
                    None => v,
                }
            }
        });
    }
    Some(match (v, s.get("properties").and_then(Value::as_object)) {
        (Value::Object(o), Some(props)) => Value::Object(
            o.into_iter()
                .filter_map(|(k, fv)| match props.get(&k) {
                    Some(ps) => shape(fv, ps).map(|fv| (k, fv)),
                    None => Some((k, fv)),
                })
                .collect(),
        ),
        (Value::Array(items), _) => match s.get("items") {
            Some(is) => Value::Array(
                items
                    .into_iter()
                    .map(|i| shape(i, is).unwrap_or(Value::Null))
                    .collect(),
            ),
            None => Value::Array(items),
        },
        (v, _) => v,
    })
}

fn tags_match(v: &Value, alt: &Value) -> bool {
    let Some(props) = alt.get("properties").and_then(Value::as_object) else {
        return false;
    };
    props
        .iter()
        .filter_map(|(k, p)| p.get("const").map(|c| (k, c)))
        .all(|(k, c)| v.get(k) == Some(c))
}

/// The Foxglove shape → serde's own JSON (inverse of [`shape`]).
pub fn unshape(v: Value, s: &Value) -> Value {
    if let Some(inner) = non_null(s) {
        return unshape(v, &inner);
    }
    if let Some(alts) = alternatives(s) {
        return match enum_shape(alts) {
            EnumShape::External(_, data) => match v {
                Value::Object(mut o) => {
                    let Some(Value::String(name)) = o.remove(VARIANT) else {
                        return Value::Object(o);
                    };
                    match o.remove(&name) {
                        Some(payload) => {
                            let ps = data.iter().find(|(n, _)| *n == name).map(|(_, p)| *p);
                            let payload = match ps {
                                Some(ps) => unshape(payload, ps),
                                None => payload,
                            };
                            json!({ name: payload })
                        }
                        None => Value::String(name),
                    }
                }
                other => other,
            },
            EnumShape::Merged(alts) => match alts.iter().find(|a| tags_match(&v, a)) {
                Some(a) => unshape(v, a),
                None => v,
            },
            EnumShape::Strings(_) => v,
        };
    }
    match (v, s.get("properties").and_then(Value::as_object)) {
        (Value::Object(o), Some(props)) => Value::Object(
            o.into_iter()
                .map(|(k, fv)| {
                    let fv = match props.get(&k) {
                        Some(ps) => unshape(fv, ps),
                        None => fv,
                    };
                    (k, fv)
                })
                .collect(),
        ),
        (Value::Array(items), _) => match s.get("items") {
            Some(is) => Value::Array(items.into_iter().map(|i| unshape(i, is)).collect()),
            None => Value::Array(items),
        },
        (v, _) => v,
    }
}

/// Checks a schema against the rules of Foxglove's JSON Schema reader (see
/// the module doc); the path of the first field it would refuse.
pub fn foxglove_readable(s: &Value) -> Result<(), String> {
    fn object(s: &Value, path: &str) -> Result<(), String> {
        if s.get("type").and_then(Value::as_str) != Some("object") {
            return Err(format!("{path}: not \"type\": \"object\""));
        }
        let Some(props) = s.get("properties").and_then(Value::as_object) else {
            return Err(format!("{path}: object without properties"));
        };
        for (name, p) in props {
            field(p, &format!("{path}.{name}"))?;
        }
        Ok(())
    }
    fn field(p: &Value, path: &str) -> Result<(), String> {
        if let Some(alts) = p.get("oneOf").and_then(Value::as_array) {
            return if alts
                .iter()
                .all(|a| a.get("const").is_some_and(Value::is_number))
            {
                Ok(())
            } else {
                Err(format!("{path}: oneOf of non-numbers"))
            };
        }
        if p.get("$ref").is_some() || p.get("anyOf").is_some() || p.get("allOf").is_some() {
            return Err(format!("{path}: $ref/anyOf/allOf"));
        }
        match p.get("type").and_then(Value::as_str) {
            Some("boolean" | "string" | "number" | "integer") => Ok(()),
            Some("object") => object(p, path),
            Some("array") => match p.get("items") {
                Some(i) if i.get("type").and_then(Value::as_str) == Some("object") => {
                    object(i, path)
                }
                Some(i) => field(i, path),
                None => Err(format!("{path}: array without items")),
            },
            other => Err(format!("{path}: type {other:?}")),
        }
    }
    object(s, "")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
    enum Cmd {
        /// A unit variant.
        Stop,
        Move {
            slot: u8,
        },
        Mode(Mode),
    }
    #[derive(Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
    enum Mode {
        /// Slow.
        Slow,
        /// Fast.
        Fast,
    }
    #[derive(Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
    #[serde(tag = "event", rename_all = "snake_case")]
    enum Ev {
        Lost { reason: String },
        Retry { seq: u16 },
    }
    #[derive(Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
    struct Msg {
        cmd: Cmd,
        tick: Option<u32>,
        inner: Option<Cmd>,
        ev: Ev,
        mode: Mode,
        list: Vec<Cmd>,
    }

    fn round_trip(m: &Msg) -> Value {
        let t = JsonType::<Msg>::new("test.Msg");
        let mut out = Vec::new();
        t.encode(m, &mut out).unwrap();
        let shaped: Value = serde_json::from_slice(&out).unwrap();
        let back: Msg = serde_json::from_value(t.unshape(shaped.clone())).unwrap();
        assert_eq!(&back, m);
        shaped
    }

    #[test]
    fn schema_is_in_the_subset_foxglove_reads_and_values_round_trip() {
        let t = JsonType::<Msg>::new("test.Msg");
        foxglove_readable(&t.schema).unwrap();
        assert!(foxglove_readable(&schemars_schema::<Msg>()).is_err());
        assert_eq!(t.schema["title"], "test.Msg");
        let m = Msg {
            cmd: Cmd::Move { slot: 6 },
            tick: None,
            inner: Some(Cmd::Stop),
            ev: Ev::Retry { seq: 3 },
            mode: Mode::Fast,
            list: vec![Cmd::Mode(Mode::Slow), Cmd::Stop],
        };
        let v = round_trip(&m);
        assert_eq!(v["cmd"], json!({"variant": "Move", "Move": {"slot": 6}}));
        assert!(v.get("tick").is_none(), "None is left out: {v}");
        assert_eq!(v["inner"], json!({"variant": "Stop"}));
        assert_eq!(v["ev"], json!({"event": "retry", "seq": 3}));
        assert_eq!(v["mode"], "Fast");
        assert_eq!(v["list"][0], json!({"variant": "Mode", "Mode": "Slow"}));
        let props = &t.schema["properties"];
        assert_eq!(props["tick"]["type"], "integer");
        assert_eq!(props["mode"]["enum"], json!(["Slow", "Fast"]));
        assert_eq!(
            props["ev"]["properties"]["event"]["enum"],
            json!(["lost", "retry"])
        );
        assert_eq!(
            props["cmd"]["properties"]["variant"]["enum"],
            json!(["Stop", "Move", "Mode"])
        );
        let required = t.schema["required"].as_array().unwrap();
        assert!(!required.contains(&json!("tick")), "{required:?}");
        assert!(required.contains(&json!("cmd")));
        round_trip(&Msg {
            tick: Some(7),
            inner: None,
            ev: Ev::Lost { reason: "x".into() },
            ..m
        });
    }

    #[test]
    fn plain_structs_are_written_straight() {
        #[derive(Serialize, JsonSchema)]
        struct Plain {
            a: f64,
            mode: Mode,
        }
        let t = JsonType::<Plain>::new("p");
        assert!(t.direct);
        let mut out = Vec::new();
        t.encode(
            &Plain {
                a: 1.5,
                mode: Mode::Slow,
            },
            &mut out,
        )
        .unwrap();
        assert_eq!(out, br#"{"a":1.5,"mode":"Slow"}"#);
    }
}
