//! Reading and writing numeric CSV tables (header + one row per sample): the trajectories
//! `nestdex jerk` reads and the series `nestdex jerk --series` and `nestdex retarget` write.

use std::path::Path;

use crate::{Error, Result, fail};

/// A numeric table: column names and columns of values.
pub struct Table {
    /// Column names from the header.
    pub names: Vec<String>,
    /// One vector per column.
    pub columns: Vec<Vec<f64>>,
}

impl Table {
    /// Reads a CSV file with a header row; every cell must be a finite number.
    pub fn read(path: &Path) -> Result<Table> {
        let file = std::fs::File::open(path)
            .map_err(|e| Error::Failed(format!("{}: cannot open: {e}", path.display())))?;
        Self::from_reader(file, &path.display().to_string())
    }

    /// Reads CSV from any reader; `source` names it in errors.
    pub fn from_reader<R: std::io::Read>(reader: R, source: &str) -> Result<Table> {
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(true)
            .from_reader(reader);
        let names: Vec<String> = rdr
            .headers()
            .map_err(|e| Error::Failed(format!("{source}: cannot read the header: {e}")))?
            .iter()
            .map(str::to_string)
            .collect();
        if names.is_empty() || names.iter().all(|n| n.is_empty()) {
            return fail(format!("{source}: the header is empty"));
        }
        if let [only] = names.as_slice()
            && let Some(sep) = [';', '\t', ' '].into_iter().find(|c| only.contains(*c))
        {
            let sep = match sep {
                ';' => "semicolons",
                '\t' => "tabs",
                _ => "spaces",
            };
            return fail(format!(
                "{source}: the header is a single column separated by {sep}; write the file comma-separated"
            ));
        }
        let mut columns = vec![Vec::new(); names.len()];
        for (i, rec) in rdr.records().enumerate() {
            let line = i + 2;
            let rec = rec.map_err(|e| Error::Failed(format!("{source}: line {line}: {e}")))?;
            if rec.len() != names.len() {
                return fail(format!(
                    "{source}: line {line} has {} cells, the header {}",
                    rec.len(),
                    names.len()
                ));
            }
            for (c, cell) in rec.iter().enumerate() {
                let v: f64 = cell.parse().map_err(|_| {
                    Error::Failed(format!(
                        "{source}: line {line}, column '{}': '{cell}' is not a number",
                        names[c]
                    ))
                })?;
                if !v.is_finite() {
                    return fail(format!(
                        "{source}: line {line}, column '{}': value {cell} is not finite",
                        names[c]
                    ));
                }
                columns[c].push(v);
            }
        }
        Ok(Table { names, columns })
    }

    /// The column called `name`.
    pub fn column(&self, name: &str, source: &str) -> Result<&[f64]> {
        match self.names.iter().position(|n| n == name) {
            Some(i) => Ok(&self.columns[i]),
            None => fail(format!("{source}: missing column '{name}'")),
        }
    }
}

/// Writes columns with a header to `path`, atomically (the file is complete or not there).
pub fn write_columns(path: &Path, names: &[String], columns: &[&[f64]]) -> Result<()> {
    let io = |e: csv::Error| Error::Failed(format!("{}: write failed: {e}", path.display()));
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record(names).map_err(io)?;
    let rows = columns.first().map_or(0, |c| c.len());
    for r in 0..rows {
        w.write_record(columns.iter().map(|c| format!("{}", c[r])))
            .map_err(io)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| Error::Failed(format!("{}: write failed: {e}", path.display())))?;
    nestdex_data::atomic::write_atomic(path, &bytes)
        .map_err(|e| Error::Failed(format!("{}: cannot create: {e}", path.display())))
}
