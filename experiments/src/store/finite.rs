//! The one rule for floats in results files: a non-finite value is refused at the source, with
//! the path of the quantity that held it, before anything is written (JSON has no NaN or ∞:
//! `serde_json` would write `null`, which no `f32`/`f64` field reads back).
//!
//! [`first_non_finite`] walks any `Serialize` value as serde presents it — struct fields by
//! name, sequence items by index, map entries by key — and returns the path of the first
//! NaN or infinite `f32`/`f64`.

use serde::ser::{self, Serialize};
use std::fmt;

/// The path (e.g. `episodes[3].min_cost`) and value of the first non-finite float in `value`.
pub fn first_non_finite<T: Serialize + ?Sized>(value: &T) -> Option<(String, f64)> {
    let mut w = Walker::default();
    match value.serialize(&mut w) {
        Err(Found(path, v)) if !v.is_finite() => Some((path, v)),
        _ => None,
    }
}

/// The walk stops at the first find (as the serializer's error).
#[derive(Debug)]
struct Found(String, f64);

impl fmt::Display for Found {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}", self.0, self.1)
    }
}

impl std::error::Error for Found {}

impl ser::Error for Found {
    fn custom<M: fmt::Display>(msg: M) -> Self {
        // A type that refuses to serialize: not a float problem (the write itself reports it).
        Found(format!("<{msg}>"), 0.0)
    }
}

#[derive(Default)]
struct Walker {
    path: Vec<String>,
}

impl Walker {
    fn float(&self, v: f64) -> Result<(), Found> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(Found(self.render(), v))
        }
    }

    fn render(&self) -> String {
        let mut s = String::new();
        for p in &self.path {
            if p.starts_with('[') || s.is_empty() {
                s.push_str(p);
            } else {
                s.push('.');
                s.push_str(p);
            }
        }
        if s.is_empty() { "(the value)".into() } else { s }
    }

    fn nested<T: Serialize + ?Sized>(&mut self, part: String, v: &T) -> Result<(), Found> {
        self.path.push(part);
        let r = v.serialize(&mut *self);
        self.path.pop();
        r
    }
}

/// A map key as a path part: its string form, or `{key}` for other kinds.
struct KeyName(Option<String>);

macro_rules! key_as_string {
    ($($f:ident: $t:ty),*) => {
        $(fn $f(self, v: $t) -> Result<String, Found> { Ok(v.to_string()) })*
    };
}

struct KeySerializer;

impl ser::Serializer for KeySerializer {
    type Ok = String;
    type Error = Found;
    type SerializeSeq = ser::Impossible<String, Found>;
    type SerializeTuple = ser::Impossible<String, Found>;
    type SerializeTupleStruct = ser::Impossible<String, Found>;
    type SerializeTupleVariant = ser::Impossible<String, Found>;
    type SerializeMap = ser::Impossible<String, Found>;
    type SerializeStruct = ser::Impossible<String, Found>;
    type SerializeStructVariant = ser::Impossible<String, Found>;
    key_as_string!(serialize_bool: bool, serialize_i8: i8, serialize_i16: i16, serialize_i32: i32,
        serialize_i64: i64, serialize_u8: u8, serialize_u16: u16, serialize_u32: u32,
        serialize_u64: u64, serialize_f32: f32, serialize_f64: f64, serialize_char: char,
        serialize_str: &str);
    fn serialize_bytes(self, _: &[u8]) -> Result<String, Found> {
        Ok("{bytes}".into())
    }
    fn serialize_none(self) -> Result<String, Found> {
        Ok("{none}".into())
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<String, Found> {
        v.serialize(self)
    }
    fn serialize_unit(self) -> Result<String, Found> {
        Ok("{unit}".into())
    }
    fn serialize_unit_struct(self, name: &'static str) -> Result<String, Found> {
        Ok(name.into())
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, variant: &'static str) -> Result<String, Found> {
        Ok(variant.into())
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        v: &T,
    ) -> Result<String, Found> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        _: &T,
    ) -> Result<String, Found> {
        Ok(variant.into())
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self::SerializeSeq, Found> {
        Err(Found("{key}".into(), 0.0))
    }
    fn serialize_tuple(self, _: usize) -> Result<Self::SerializeTuple, Found> {
        Err(Found("{key}".into(), 0.0))
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self::SerializeTupleStruct, Found> {
        Err(Found("{key}".into(), 0.0))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, Found> {
        Err(Found("{key}".into(), 0.0))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, Found> {
        Err(Found("{key}".into(), 0.0))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self::SerializeStruct, Found> {
        Err(Found("{key}".into(), 0.0))
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, Found> {
        Err(Found("{key}".into(), 0.0))
    }
}

impl KeyName {
    fn of<T: Serialize + ?Sized>(key: &T) -> Self {
        KeyName(key.serialize(KeySerializer).ok())
    }
}

/// Sequences, tuples and maps: the walker with a running index (and the pending map key).
struct Compound<'a> {
    w: &'a mut Walker,
    index: usize,
    key: Option<String>,
    /// A variant pushed its name onto the path: `end` pops it.
    pops: bool,
}

impl<'a> Compound<'a> {
    fn new(w: &'a mut Walker, pops: bool) -> Self {
        Compound {
            w,
            index: 0,
            key: None,
            pops,
        }
    }

    fn finish(self) -> Result<(), Found> {
        if self.pops {
            self.w.path.pop();
        }
        Ok(())
    }

    fn item<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Found> {
        let part = format!("[{}]", self.index);
        self.index += 1;
        self.w.nested(part, v)
    }
}

macro_rules! seq_like {
    ($tr:ident, $f:ident) => {
        impl ser::$tr for Compound<'_> {
            type Ok = ();
            type Error = Found;
            fn $f<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Found> {
                self.item(v)
            }
            fn end(self) -> Result<(), Found> {
                self.finish()
            }
        }
    };
}
seq_like!(SerializeSeq, serialize_element);
seq_like!(SerializeTuple, serialize_element);
seq_like!(SerializeTupleStruct, serialize_field);
seq_like!(SerializeTupleVariant, serialize_field);

impl ser::SerializeMap for Compound<'_> {
    type Ok = ();
    type Error = Found;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, k: &T) -> Result<(), Found> {
        self.key = KeyName::of(k).0;
        Ok(())
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), Found> {
        let part = self.key.take().unwrap_or_else(|| format!("[{}]", self.index));
        self.index += 1;
        self.w.nested(part, v)
    }
    fn end(self) -> Result<(), Found> {
        self.finish()
    }
}

macro_rules! struct_like {
    ($tr:ident) => {
        impl ser::$tr for Compound<'_> {
            type Ok = ();
            type Error = Found;
            fn serialize_field<T: Serialize + ?Sized>(
                &mut self,
                name: &'static str,
                v: &T,
            ) -> Result<(), Found> {
                self.w.nested(name.to_string(), v)
            }
            fn end(self) -> Result<(), Found> {
                self.finish()
            }
        }
    };
}
struct_like!(SerializeStruct);
struct_like!(SerializeStructVariant);

macro_rules! fine {
    ($($f:ident: $t:ty),*) => {
        $(fn $f(self, _: $t) -> Result<(), Found> { Ok(()) })*
    };
}

impl<'a> ser::Serializer for &'a mut Walker {
    type Ok = ();
    type Error = Found;
    type SerializeSeq = Compound<'a>;
    type SerializeTuple = Compound<'a>;
    type SerializeTupleStruct = Compound<'a>;
    type SerializeTupleVariant = Compound<'a>;
    type SerializeMap = Compound<'a>;
    type SerializeStruct = Compound<'a>;
    type SerializeStructVariant = Compound<'a>;
    fine!(serialize_bool: bool, serialize_i8: i8, serialize_i16: i16, serialize_i32: i32,
        serialize_i64: i64, serialize_u8: u8, serialize_u16: u16, serialize_u32: u32,
        serialize_u64: u64, serialize_char: char, serialize_str: &str, serialize_bytes: &[u8]);
    fn serialize_f32(self, v: f32) -> Result<(), Found> {
        self.float(v as f64)
    }
    fn serialize_f64(self, v: f64) -> Result<(), Found> {
        self.float(v)
    }
    fn serialize_none(self) -> Result<(), Found> {
        Ok(())
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<(), Found> {
        v.serialize(self)
    }
    fn serialize_unit(self) -> Result<(), Found> {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), Found> {
        Ok(())
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, _: &'static str) -> Result<(), Found> {
        Ok(())
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, _: &'static str, v: &T) -> Result<(), Found> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        v: &T,
    ) -> Result<(), Found> {
        self.nested(variant.to_string(), v)
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Compound<'a>, Found> {
        Ok(Compound::new(self, false))
    }
    fn serialize_tuple(self, _: usize) -> Result<Compound<'a>, Found> {
        Ok(Compound::new(self, false))
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Compound<'a>, Found> {
        Ok(Compound::new(self, false))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        _: usize,
    ) -> Result<Compound<'a>, Found> {
        self.path.push(variant.to_string());
        Ok(Compound::new(self, true))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Compound<'a>, Found> {
        Ok(Compound::new(self, false))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Compound<'a>, Found> {
        Ok(Compound::new(self, false))
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        _: usize,
    ) -> Result<Compound<'a>, Found> {
        self.path.push(variant.to_string());
        Ok(Compound::new(self, true))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::{Deserialize, Serialize};
    use std::collections::BTreeMap;

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    enum Kind {
        Plain,
        Scaled(f32),
        Pair(f64, f64),
        Named { gain: f64 },
    }

    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    struct Row {
        cost: f32,
        best: Option<f64>,
        kinds: Vec<Kind>,
        by_name: BTreeMap<String, [f64; 2]>,
        pair: (u32, f32),
    }

    fn row() -> Row {
        Row {
            cost: 1.5,
            best: Some(2.0),
            kinds: vec![
                Kind::Plain,
                Kind::Scaled(0.5),
                Kind::Pair(1.0, 2.0),
                Kind::Named { gain: 3.0 },
            ],
            by_name: BTreeMap::from([("a".to_string(), [1.0, 2.0])]),
            pair: (7, 0.25),
        }
    }

    #[test]
    fn every_float_is_found_by_its_path_and_finite_values_read_back() {
        let ok = row();
        assert_eq!(first_non_finite(&ok), None);
        let back: Row = serde_json::from_slice(&serde_json::to_vec(&ok).unwrap()).unwrap();
        assert_eq!(back, ok);
        // Every float field, one at a time, NaN, +∞ and −∞.
        type Edit = fn(&mut Row, f64);
        let edits: [(&str, Edit); 8] = [
            ("cost", |r, v| r.cost = v as f32),
            ("best", |r, v| r.best = Some(v)),
            ("kinds[1].Scaled", |r, v| r.kinds[1] = Kind::Scaled(v as f32)),
            ("kinds[2].Pair[1]", |r, v| r.kinds[2] = Kind::Pair(1.0, v)),
            ("kinds[3].Named.gain", |r, v| r.kinds[3] = Kind::Named { gain: v }),
            ("by_name.a[0]", |r, v| r.by_name.get_mut("a").unwrap()[0] = v),
            ("pair[1]", |r, v| r.pair.1 = v as f32),
            ("kinds[2].Pair[0]", |r, v| r.kinds[2] = Kind::Pair(v, 2.0)),
        ];
        for (path, edit) in edits {
            for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut r = row();
                edit(&mut r, v);
                let (found, value) = first_non_finite(&r).expect(path);
                assert_eq!(found, path);
                assert!(value.is_nan() == v.is_nan() && (v.is_nan() || value == v));
                // What serde_json would have written does not read back: the reason for the rule.
                let written = serde_json::to_vec(&r).unwrap();
                assert!(serde_json::from_slice::<Row>(&written).is_err() || path == "best");
            }
        }
        // A later field after a nested variant keeps its own path (the variant was popped).
        let mut r = row();
        r.pair.1 = f32::NAN;
        assert_eq!(first_non_finite(&r).unwrap().0, "pair[1]");
    }

    #[test]
    fn a_results_file_with_a_non_finite_value_is_refused_before_anything_is_written() {
        let d = std::env::temp_dir().join(format!("finite-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let mut r = row();
        r.kinds[3] = Kind::Named { gain: f64::INFINITY };
        let path = d.join("row.json");
        let e = crate::store::write_json(&path, &r).unwrap_err().to_string();
        assert!(e.contains("`kinds[3].Named.gain` is inf"), "{e}");
        assert!(!path.exists());
        crate::store::write_json(&path, &row()).unwrap();
        let back: Row = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(back, row());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
