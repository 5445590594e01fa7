//! Typed parsing of `<scan>_connectivity.json` that reports the viewpoint index and field of an error.

use std::cell::Cell;
use std::fmt;

use serde::de::{self, DeserializeSeed, IgnoredAny, MapAccess, SeqAccess, Visitor};

use crate::GraphError;

/// One object of the connectivity array (the fields the agents use).
pub(crate) struct RawViewpoint {
    pub image_id: String,
    pub pose: Vec<f64>,
    pub included: bool,
    pub unobstructed: Vec<bool>,
}

/// Where the parser was when an error happened.
#[derive(Default)]
struct Cursor {
    index: Cell<Option<usize>>,
    field: Cell<Option<&'static str>>,
}

struct ArraySeed<'c>(&'c Cursor);
struct ItemSeed<'c>(&'c Cursor);

impl<'de> DeserializeSeed<'de> for ArraySeed<'_> {
    type Value = Vec<RawViewpoint>;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for ArraySeed<'_> {
    type Value = Vec<RawViewpoint>;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an array of viewpoint objects")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(64));
        loop {
            self.0.index.set(Some(out.len()));
            self.0.field.set(None);
            match seq.next_element_seed(ItemSeed(self.0))? {
                Some(v) => out.push(v),
                None => break,
            }
        }
        self.0.index.set(None);
        Ok(out)
    }
}

impl<'de> DeserializeSeed<'de> for ItemSeed<'_> {
    type Value = RawViewpoint;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for ItemSeed<'_> {
    type Value = RawViewpoint;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a viewpoint object with image_id, pose, included, unobstructed")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let c = self.0;
        let (mut image_id, mut pose, mut included, mut unobstructed) = (None, None, None, None);
        while let Some(key) = map.next_key::<String>()? {
            match key.as_str() {
                "image_id" => {
                    c.field.set(Some("image_id"));
                    set(c, &mut image_id, "image_id", map.next_value()?)?
                }
                "pose" => {
                    c.field.set(Some("pose"));
                    set(c, &mut pose, "pose", map.next_value()?)?
                }
                "included" => {
                    c.field.set(Some("included"));
                    set(c, &mut included, "included", map.next_value()?)?
                }
                "unobstructed" => {
                    c.field.set(Some("unobstructed"));
                    set(c, &mut unobstructed, "unobstructed", map.next_value()?)?
                }
                _ => {
                    c.field.set(None);
                    map.next_value::<IgnoredAny>()?;
                }
            }
            c.field.set(None);
        }
        let req = |name: &'static str| {
            c.field.set(Some(name));
            de::Error::missing_field(name)
        };
        Ok(RawViewpoint {
            image_id: image_id.ok_or_else(|| req("image_id"))?,
            pose: pose.ok_or_else(|| req("pose"))?,
            included: included.ok_or_else(|| req("included"))?,
            unobstructed: unobstructed.ok_or_else(|| req("unobstructed"))?,
        })
    }
}

fn set<T, E: de::Error>(
    c: &Cursor,
    slot: &mut Option<T>,
    name: &'static str,
    v: T,
) -> Result<(), E> {
    if slot.is_some() {
        c.field.set(Some(name));
        return Err(E::duplicate_field(name));
    }
    *slot = Some(v);
    Ok(())
}

/// Parses the connectivity array; `origin` names the file in errors.
pub(crate) fn parse_connectivity(
    json: &str,
    origin: &str,
) -> Result<Vec<RawViewpoint>, GraphError> {
    let cursor = Cursor::default();
    let mut de = serde_json::Deserializer::from_str(json);
    let result = ArraySeed(&cursor)
        .deserialize(&mut de)
        .and_then(|v| de.end().map(|()| v));
    result.map_err(|e| GraphError::Json {
        file: origin.to_string(),
        index: cursor.index.get(),
        field: cursor.field.get().map(str::to_string),
        message: e.to_string(),
    })
}
