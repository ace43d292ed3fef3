//! Column tables: the one data structure stages exchange, stored as Parquet.
//!
//! A small typed wrapper over Arrow record batches with a stable schema (column
//! order and types as built) and Parquet key-value metadata (units, provenance).
//!
//! Artifact tables are defined once, as a row struct (`#[derive(Serialize,
//! Deserialize)]`, one field per column, in column order) written with
//! [`Table::from_rows`] and read back with [`Table::rows`]: the struct is the
//! schema, so no column name is spelled twice. The conversion is serde_arrow's;
//! scalar fields only (f64, i64, bool, String, and field-less enums as strings).

use anyhow::{Context, Result, anyhow, bail};
use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_arrow::schema::{SchemaLike, TracingOptions};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// One typed column.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    F64(Vec<f64>),
    I64(Vec<i64>),
    Str(Vec<String>),
    Bool(Vec<bool>),
}

impl Column {
    pub fn len(&self) -> usize {
        match self {
            Column::F64(v) => v.len(),
            Column::I64(v) => v.len(),
            Column::Str(v) => v.len(),
            Column::Bool(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn type_name(&self) -> &'static str {
        match self {
            Column::F64(_) => "f64",
            Column::I64(_) => "i64",
            Column::Str(_) => "string",
            Column::Bool(_) => "bool",
        }
    }
}

impl From<Vec<f64>> for Column {
    fn from(v: Vec<f64>) -> Self {
        Column::F64(v)
    }
}
impl From<Vec<i64>> for Column {
    fn from(v: Vec<i64>) -> Self {
        Column::I64(v)
    }
}
impl From<Vec<String>> for Column {
    fn from(v: Vec<String>) -> Self {
        Column::Str(v)
    }
}
impl From<Vec<&str>> for Column {
    fn from(v: Vec<&str>) -> Self {
        Column::Str(v.into_iter().map(String::from).collect())
    }
}
impl From<Vec<bool>> for Column {
    fn from(v: Vec<bool>) -> Self {
        Column::Bool(v)
    }
}

/// A named, ordered set of equally long columns plus key-value metadata.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    names: Vec<String>,
    columns: Vec<Column>,
    /// Written as Parquet key-value metadata (sorted, so files are reproducible).
    pub meta: BTreeMap<String, String>,
}

impl Table {
    pub fn new() -> Self {
        Self::default()
    }

    /// Append a column; all columns must have the same length.
    pub fn with(mut self, name: &str, col: impl Into<Column>) -> Self {
        self.push(name, col);
        self
    }

    pub fn push(&mut self, name: &str, col: impl Into<Column>) {
        let col = col.into();
        assert!(!self.names.iter().any(|n| n == name), "duplicate column `{name}`");
        if let Some(first) = self.columns.first() {
            assert_eq!(first.len(), col.len(), "column `{name}` has {} rows, table has {}", col.len(), first.len());
        }
        self.names.push(name.to_string());
        self.columns.push(col);
    }

    pub fn with_meta(mut self, key: &str, value: impl Into<String>) -> Self {
        self.meta.insert(key.to_string(), value.into());
        self
    }

    pub fn n_rows(&self) -> usize {
        self.columns.first().map_or(0, Column::len)
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn column(&self, name: &str) -> Result<&Column> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| &self.columns[i])
            .ok_or_else(|| anyhow!("table has no column `{name}` (columns: {})", self.names.join(", ")))
    }

    pub fn f64(&self, name: &str) -> Result<&[f64]> {
        match self.column(name)? {
            Column::F64(v) => Ok(v),
            c => bail!("column `{name}` is {}, expected f64", c.type_name()),
        }
    }
    pub fn i64(&self, name: &str) -> Result<&[i64]> {
        match self.column(name)? {
            Column::I64(v) => Ok(v),
            c => bail!("column `{name}` is {}, expected i64", c.type_name()),
        }
    }
    pub fn str(&self, name: &str) -> Result<&[String]> {
        match self.column(name)? {
            Column::Str(v) => Ok(v),
            c => bail!("column `{name}` is {}, expected string", c.type_name()),
        }
    }
    pub fn bool(&self, name: &str) -> Result<&[bool]> {
        match self.column(name)? {
            Column::Bool(v) => Ok(v),
            c => bail!("column `{name}` is {}, expected bool", c.type_name()),
        }
    }

    fn to_batch(&self) -> Result<RecordBatch> {
        let mut fields = Vec::with_capacity(self.names.len());
        let mut arrays: Vec<ArrayRef> = Vec::with_capacity(self.names.len());
        for (name, col) in self.names.iter().zip(&self.columns) {
            let (dt, arr): (DataType, ArrayRef) = match col {
                Column::F64(v) => (DataType::Float64, Arc::new(Float64Array::from(v.clone()))),
                Column::I64(v) => (DataType::Int64, Arc::new(Int64Array::from(v.clone()))),
                Column::Str(v) => (DataType::Utf8, Arc::new(StringArray::from(v.clone()))),
                Column::Bool(v) => (DataType::Boolean, Arc::new(BooleanArray::from(v.clone()))),
            };
            fields.push(Field::new(name, dt, false));
            arrays.push(arr);
        }
        Ok(RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays)?)
    }

    /// Serialize to Parquet bytes (deterministic for equal tables).
    pub fn to_parquet_bytes(&self) -> Result<Vec<u8>> {
        let batch = self.to_batch()?;
        let kv: Vec<KeyValue> = self.meta.iter().map(|(k, v)| KeyValue::new(k.clone(), v.clone())).collect();
        let props = WriterProperties::builder().set_key_value_metadata(Some(kv)).build();
        let mut buf = Vec::new();
        let mut w = ArrowWriter::try_new(&mut buf, batch.schema(), Some(props))?;
        w.write(&batch)?;
        w.close()?;
        Ok(buf)
    }

    /// Read a Parquet file written by [`Table::to_parquet_bytes`].
    pub fn read_parquet(path: &Path) -> Result<Table> {
        let file = std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
        Table::parse_parquet(file, &path.display().to_string())
    }

    /// Parse Parquet bytes already read (and hash-checked) by the caller; `what`
    /// names them in errors.
    pub fn from_parquet_bytes(bytes: Vec<u8>, what: &str) -> Result<Table> {
        Table::parse_parquet(bytes::Bytes::from(bytes), what)
    }

    fn parse_parquet<R: parquet::file::reader::ChunkReader + 'static>(source: R, what: &str) -> Result<Table> {
        let builder = ParquetRecordBatchReaderBuilder::try_new(source)
            .with_context(|| format!("{what} is not a readable Parquet file"))?;
        let mut meta = BTreeMap::new();
        if let Some(kv) = builder.metadata().file_metadata().key_value_metadata() {
            for e in kv {
                // arrow-rs stores the Arrow schema under this key; it is not ours.
                if e.key != "ARROW:schema" {
                    meta.insert(e.key.clone(), e.value.clone().unwrap_or_default());
                }
            }
        }
        // An empty table has no batch: its columns come from the schema.
        let empty = RecordBatch::new_empty(builder.schema().clone());
        let reader = builder.build()?;
        let mut table: Option<Table> = None;
        for batch in reader {
            let batch = batch.with_context(|| format!("reading {what}"))?;
            let t = Table::from_batch(&batch).with_context(|| what.to_string())?;
            match &mut table {
                None => table = Some(t),
                Some(acc) => acc.extend(t)?,
            }
        }
        let mut table = match table {
            Some(t) => t,
            None => Table::from_batch(&empty).with_context(|| what.to_string())?,
        };
        table.meta = meta;
        Ok(table)
    }

    /// Columns of a record batch (the types [`Column`] supports).
    fn from_batch(batch: &RecordBatch) -> Result<Table> {
        let schema = batch.schema();
        let mut t = Table::new();
        for (f, a) in schema.fields().iter().zip(batch.columns()) {
            let col = match f.data_type() {
                DataType::Float64 => Column::F64(a.as_any().downcast_ref::<Float64Array>().unwrap().values().to_vec()),
                DataType::Int64 => Column::I64(a.as_any().downcast_ref::<Int64Array>().unwrap().values().to_vec()),
                DataType::Utf8 => {
                    let s = a.as_any().downcast_ref::<StringArray>().unwrap();
                    Column::Str((0..s.len()).map(|k| s.value(k).to_string()).collect())
                }
                DataType::Boolean => {
                    let b = a.as_any().downcast_ref::<BooleanArray>().unwrap();
                    Column::Bool((0..b.len()).map(|k| b.value(k)).collect())
                }
                dt => bail!("unsupported column type {dt} for `{}`", f.name()),
            };
            t.push(f.name(), col);
        }
        Ok(t)
    }

    /// Append the rows of a table with the same columns.
    fn extend(&mut self, other: Table) -> Result<()> {
        anyhow::ensure!(self.names == other.names, "record batches with different columns");
        for (a, b) in self.columns.iter_mut().zip(other.columns) {
            match (a, b) {
                (Column::F64(a), Column::F64(b)) => a.extend(b),
                (Column::I64(a), Column::I64(b)) => a.extend(b),
                (Column::Str(a), Column::Str(b)) => a.extend(b),
                (Column::Bool(a), Column::Bool(b)) => a.extend(b),
                _ => bail!("record batches with different column types"),
            }
        }
        Ok(())
    }

    /// A table with one row per element of `rows`, columns in field order.
    pub fn from_rows<T: Serialize + DeserializeOwned>(rows: &[T]) -> Result<Table> {
        let traced = Vec::<arrow_schema::FieldRef>::from_type::<T>(row_tracing())
            .with_context(|| format!("row type {}", std::any::type_name::<T>()))?;
        // Enum columns are traced as dictionaries; they are stored as plain strings.
        let fields: Vec<arrow_schema::FieldRef> = traced
            .into_iter()
            .map(|f| match f.data_type() {
                DataType::Dictionary(_, v) if **v == DataType::Utf8 => {
                    Arc::new(Field::new(f.name(), DataType::Utf8, f.is_nullable()))
                }
                _ => f,
            })
            .collect();
        let batch = serde_arrow::to_record_batch(&fields, &rows)
            .with_context(|| format!("rows of {}", std::any::type_name::<T>()))?;
        Table::from_batch(&batch)
    }

    /// The rows of this table as `T` (by column name; extra columns are an error
    /// only where `T` denies unknown fields).
    pub fn rows<T: Serialize + DeserializeOwned>(&self) -> Result<Vec<T>> {
        let batch = self.to_batch()?;
        serde_arrow::from_record_batch(&batch).with_context(|| {
            format!("reading rows of {} from columns {}", std::any::type_name::<T>(), self.names.join(", "))
        })
    }
}

/// Schema tracing for row structs: plain UTF-8 strings (as [`Table`] writes
/// them) and field-less enums as their serde names.
fn row_tracing() -> TracingOptions {
    TracingOptions::default().strings_as_large_utf8(false).enums_without_data_as_strings(true)
}

/// Test helper: rows → Parquet bytes → rows must give back the same rows.
pub fn assert_round_trip<T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug>(rows: &[T]) {
    let t = Table::from_rows(rows).expect("rows convert to a table");
    let dir = tempfile::tempdir().expect("temp dir");
    let p = dir.path().join("t.parquet");
    std::fs::write(&p, t.to_parquet_bytes().expect("table serializes")).expect("write");
    let back: Vec<T> = Table::read_parquet(&p).expect("read back").rows().expect("rows");
    assert_eq!(back, rows);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, PartialEq, Serialize, serde::Deserialize)]
    #[serde(rename_all = "lowercase")]
    enum Kind {
        Soft,
        Control,
    }

    #[derive(Debug, PartialEq, Serialize, serde::Deserialize)]
    struct Row {
        runner: String,
        #[serde(rename = "W")]
        w: f64,
        n: i64,
        ok: bool,
        kind: Kind,
    }

    #[test]
    fn row_structs_round_trip_with_their_field_names_as_columns() {
        let rows = vec![
            Row { runner: "S001-M00".into(), w: 0.1, n: -3, ok: true, kind: Kind::Soft },
            Row { runner: "S001-M01".into(), w: f64::MAX, n: 7, ok: false, kind: Kind::Control },
        ];
        assert_round_trip(&rows);
        let t = Table::from_rows(&rows).unwrap();
        assert_eq!(t.names(), ["runner", "W", "n", "ok", "kind"]);
        assert_eq!(t.str("kind").unwrap(), ["soft", "control"]);
        // Written by hand with the same columns, the Parquet bytes are the same.
        let by_hand = Table::new()
            .with("runner", vec!["S001-M00", "S001-M01"])
            .with("W", vec![0.1, f64::MAX])
            .with("n", vec![-3i64, 7])
            .with("ok", vec![true, false])
            .with("kind", vec!["soft", "control"]);
        assert_eq!(t.to_parquet_bytes().unwrap(), by_hand.to_parquet_bytes().unwrap());
        assert_round_trip::<Row>(&[]);
        assert!(t.rows::<Kind>().is_err());
    }

    #[test]
    fn parquet_round_trip_is_exact_and_deterministic() {
        let t = Table::new()
            .with("runner", vec!["S001-M00", "S001-M01"])
            .with("w", vec![1i64, 10])
            .with("j", vec![0.1f64, std::f64::consts::PI / 3.0])
            .with("ok", vec![true, false])
            .with_meta("unit.j", "-");
        let bytes = t.to_parquet_bytes().unwrap();
        assert_eq!(bytes, t.to_parquet_bytes().unwrap());
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.parquet");
        std::fs::write(&p, &bytes).unwrap();
        let r = Table::read_parquet(&p).unwrap();
        assert_eq!(r, t);
        assert!(r.f64("w").is_err());
        assert!(r.column("nope").unwrap_err().to_string().contains("nope"));
    }
}
