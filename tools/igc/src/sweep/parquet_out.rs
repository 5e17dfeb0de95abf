//! `flights.parquet` beside `flights.csv`: the same rows, typed (the flight and the failsafe
//! episodes as INT64, inputs and figures as DOUBLE, `success` BOOLEAN, text as UTF-8; an empty
//! cell is a null), written from `flights.csv` in row groups, so a resumed or merged sweep
//! writes it alike and memory stays bounded. Uncompressed: the crate is built without codecs.

use super::flight::header;
use super::spec::{Sweep, Values};
use parquet::basic::{ConvertedType, Repetition, Type as Physical};
use parquet::data_type::{BoolType, ByteArray, ByteArrayType, DoubleType, Int64Type};
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::Type;
use std::path::Path;
use std::sync::Arc;

/// Rows per row group.
const ROW_GROUP: usize = 65_536;

/// A column's type and its buffered values (with definition levels when nullable).
enum Column {
    Int(Vec<i64>, Vec<i16>, bool),
    Double(Vec<f64>, Vec<i16>),
    Bool(Vec<bool>),
    Text(Vec<ByteArray>, Vec<i16>),
}

impl Column {
    fn physical(&self) -> (Physical, Repetition) {
        match self {
            Column::Int(_, _, true) => (Physical::INT64, Repetition::OPTIONAL),
            Column::Int(..) => (Physical::INT64, Repetition::REQUIRED),
            Column::Double(..) => (Physical::DOUBLE, Repetition::OPTIONAL),
            Column::Bool(_) => (Physical::BOOLEAN, Repetition::REQUIRED),
            Column::Text(..) => (Physical::BYTE_ARRAY, Repetition::OPTIONAL),
        }
    }

    /// Takes one cell; the error says why it is not of the column's type.
    fn push(&mut self, cell: &str) -> Result<(), String> {
        let bad = |what: &str| format!("{cell:?} is not {what}");
        match self {
            Column::Int(v, d, nullable) => {
                if *nullable && cell.is_empty() {
                    d.push(0);
                } else {
                    v.push(cell.parse().map_err(|_| bad("a whole number"))?);
                    d.push(1);
                }
            }
            Column::Double(_, d) if cell.is_empty() => d.push(0),
            Column::Double(v, d) => {
                v.push(cell.parse().map_err(|_| bad("a number"))?);
                d.push(1);
            }
            Column::Bool(v) => v.push(cell == "true"),
            Column::Text(_, d) if cell.is_empty() => d.push(0),
            Column::Text(v, d) => {
                v.push(ByteArray::from(cell.as_bytes().to_vec()));
                d.push(1);
            }
        }
        Ok(())
    }

    /// Writes the buffered values into `w` and empties the buffer.
    fn write(
        &mut self,
        w: &mut parquet::file::writer::SerializedColumnWriter,
    ) -> parquet::errors::Result<()> {
        match self {
            Column::Int(v, d, nullable) => {
                let levels = nullable.then_some(&d[..]);
                w.typed::<Int64Type>().write_batch(v, levels, None)?;
                v.clear();
                d.clear();
            }
            Column::Double(v, d) => {
                w.typed::<DoubleType>().write_batch(v, Some(d), None)?;
                v.clear();
                d.clear();
            }
            Column::Bool(v) => {
                w.typed::<BoolType>().write_batch(v, None, None)?;
                v.clear();
            }
            Column::Text(v, d) => {
                w.typed::<ByteArrayType>().write_batch(v, Some(d), None)?;
                v.clear();
                d.clear();
            }
        }
        Ok(())
    }
}

/// The columns of `sweep`'s rows, in `flights.csv`'s order.
fn columns(sweep: &Sweep) -> Vec<Column> {
    let mut c = vec![Column::Int(Vec::new(), Vec::new(), false)];
    for d in &sweep.dims {
        let numeric = match &d.values {
            Values::Random(_) => true,
            Values::Grid(v) => v.iter().all(|x| x.is_float() || x.is_integer()),
        };
        c.push(if numeric {
            Column::Double(Vec::new(), Vec::new())
        } else {
            Column::Text(Vec::new(), Vec::new())
        });
    }
    // The windows' |D|, capture_time, min_clearance, saturation_time.
    for _ in 0..sweep.windows.len() + 3 {
        c.push(Column::Double(Vec::new(), Vec::new()));
    }
    c.push(Column::Int(Vec::new(), Vec::new(), true));
    c.push(Column::Bool(Vec::new()));
    c.push(Column::Text(Vec::new(), Vec::new()));
    c
}

/// Writes `out/flights.parquet` from `out/flights.csv`.
pub fn write(sweep: &Sweep, out: &Path) -> Result<(), String> {
    let csv_path = out.join("flights.csv");
    let path = out.join("flights.parquet");
    let name = path.display().to_string();
    let pq = |e: parquet::errors::ParquetError| format!("{name}: {e}");
    let names = header(sweep);
    let mut cols = columns(sweep);
    let fields = names
        .iter()
        .zip(&cols)
        .map(|(n, c)| {
            let (physical, repetition) = c.physical();
            let mut b = Type::primitive_type_builder(n, physical).with_repetition(repetition);
            if physical == Physical::BYTE_ARRAY {
                b = b.with_converted_type(ConvertedType::UTF8);
            }
            b.build().map(Arc::new)
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(pq)?;
    let schema = Type::group_type_builder("flights")
        .with_fields(fields)
        .build()
        .map_err(pq)?;
    let file = std::fs::File::create(&path).map_err(|e| format!("{name}: {e}"))?;
    let props = Arc::new(WriterProperties::builder().build());
    let mut writer = SerializedFileWriter::new(file, Arc::new(schema), props).map_err(pq)?;
    let mut reader =
        csv::Reader::from_path(&csv_path).map_err(|e| format!("{}: {e}", csv_path.display()))?;
    let mut buffered = 0usize;
    for rec in reader.records() {
        let rec = rec.map_err(|e| format!("{}: {e}", csv_path.display()))?;
        let line = rec.position().map_or(0, |p| p.line());
        for ((c, cell), n) in cols.iter_mut().zip(rec.iter()).zip(&names) {
            c.push(cell)
                .map_err(|m| format!("{}:{line}: `{n}`: {m}", csv_path.display()))?;
        }
        buffered += 1;
        if buffered == ROW_GROUP {
            flush(&mut cols, &mut writer).map_err(pq)?;
            buffered = 0;
        }
    }
    if buffered > 0 {
        flush(&mut cols, &mut writer).map_err(pq)?;
    }
    writer.close().map_err(pq)?;
    Ok(())
}

/// Writes the buffered rows of `cols` as one row group.
fn flush(
    cols: &mut [Column],
    writer: &mut SerializedFileWriter<std::fs::File>,
) -> parquet::errors::Result<()> {
    let mut rg = writer.next_row_group()?;
    for c in cols.iter_mut() {
        let mut w = rg.next_column()?.ok_or_else(|| {
            parquet::errors::ParquetError::General("fewer columns than the schema's".into())
        })?;
        c.write(&mut w)?;
        w.close()?;
    }
    rg.close().map(|_| ())
}
