//! Column tables: the one data structure stages exchange, stored as Parquet.
//!
//! A small typed wrapper over Arrow record batches so that stage code builds and
//! reads tables by column name, with a stable schema (column order and types as
//! built) and Parquet key-value metadata (units, provenance).

use anyhow::{Context, Result, anyhow, bail};
use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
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
        let builder = ParquetRecordBatchReaderBuilder::try_new(file)
            .with_context(|| format!("{} is not a readable Parquet file", path.display()))?;
        let mut meta = BTreeMap::new();
        if let Some(kv) = builder.metadata().file_metadata().key_value_metadata() {
            for e in kv {
                // arrow-rs stores the Arrow schema under this key; it is not ours.
                if e.key != "ARROW:schema" {
                    meta.insert(e.key.clone(), e.value.clone().unwrap_or_default());
                }
            }
        }
        let schema = builder.schema().clone();
        let reader = builder.build()?;
        let mut cols: Vec<Column> = schema
            .fields()
            .iter()
            .map(|f| match f.data_type() {
                DataType::Float64 => Ok(Column::F64(vec![])),
                DataType::Int64 => Ok(Column::I64(vec![])),
                DataType::Utf8 => Ok(Column::Str(vec![])),
                DataType::Boolean => Ok(Column::Bool(vec![])),
                dt => Err(anyhow!("{}: unsupported column type {dt} for `{}`", path.display(), f.name())),
            })
            .collect::<Result<_>>()?;
        for batch in reader {
            let batch = batch.with_context(|| format!("reading {}", path.display()))?;
            for (i, col) in cols.iter_mut().enumerate() {
                let a = batch.column(i);
                match col {
                    Column::F64(v) => v.extend(a.as_any().downcast_ref::<Float64Array>().unwrap().values().iter()),
                    Column::I64(v) => v.extend(a.as_any().downcast_ref::<Int64Array>().unwrap().values().iter()),
                    Column::Str(v) => {
                        let s = a.as_any().downcast_ref::<StringArray>().unwrap();
                        v.extend((0..s.len()).map(|k| s.value(k).to_string()))
                    }
                    Column::Bool(v) => {
                        let b = a.as_any().downcast_ref::<BooleanArray>().unwrap();
                        v.extend((0..b.len()).map(|k| b.value(k)))
                    }
                }
            }
        }
        Ok(Table { names: schema.fields().iter().map(|f| f.name().clone()).collect(), columns: cols, meta })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
