//! Reading a recording back: the daemon's `record` files (CSV or JSON
//! lines, one sample per row) and `monitor --csv` files (one window per
//! row, with `_min` and `_max` columns). Both are tables of named numeric
//! columns with a time column `t_s`.

use anyhow::{bail, Context, Result};
use std::path::Path;

/// Named columns of numbers; NaN where a cell is empty or not a number.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Column names, in file order.
    pub columns: Vec<String>,
    /// Rows, each as long as `columns`.
    pub rows: Vec<Vec<f64>>,
}

impl Table {
    /// Reads `path`: CSV if its first non-comment line is not a JSON
    /// object, JSON lines otherwise. Lines starting with `#` are comments.
    pub fn read(path: &Path) -> Result<Table> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let table = if text
            .lines()
            .find(|l| !l.trim().is_empty() && !l.starts_with('#'))
            .is_some_and(|l| l.trim_start().starts_with('{'))
        {
            Table::from_jsonl(&text)
        } else {
            Table::from_csv(&text)
        }
        .with_context(|| format!("{} is not a recording", path.display()))?;
        if table.rows.is_empty() {
            bail!("{} holds no samples", path.display());
        }
        Ok(table)
    }

    /// A CSV table with a header line.
    pub fn from_csv(text: &str) -> Result<Table> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
        let Some((_, header)) = lines.next() else {
            bail!("empty file");
        };
        let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
        let mut rows = Vec::new();
        for (k, line) in lines {
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != columns.len() {
                bail!(
                    "line {} has {} cells, the header {}",
                    k + 1,
                    cells.len(),
                    columns.len()
                );
            }
            rows.push(
                cells
                    .iter()
                    .map(|c| c.trim().parse::<f64>().unwrap_or(f64::NAN))
                    .collect(),
            );
        }
        Ok(Table { columns, rows })
    }

    /// JSON lines: one object per line; a number is a column, an object
    /// `{last, min, max}` three (`name`, `name_min`, `name_max`).
    pub fn from_jsonl(text: &str) -> Result<Table> {
        let mut columns: Vec<String> = Vec::new();
        let mut rows: Vec<Vec<f64>> = Vec::new();
        for (k, line) in text.lines().enumerate() {
            if line.trim().is_empty() || line.starts_with('#') {
                continue;
            }
            let value: serde_json::Value = serde_json::from_str(line)
                .with_context(|| format!("line {} is not JSON", k + 1))?;
            let serde_json::Value::Object(object) = value else {
                bail!("line {} is not a JSON object", k + 1);
            };
            let mut cells: Vec<(String, f64)> = Vec::new();
            flatten("", &object, &mut cells);
            let mut row = vec![f64::NAN; columns.len()];
            for (name, v) in cells {
                match columns.iter().position(|c| *c == name) {
                    Some(i) => row[i] = v,
                    None => {
                        columns.push(name);
                        for r in &mut rows {
                            r.push(f64::NAN);
                        }
                        row.push(v);
                    }
                }
            }
            rows.push(row);
        }
        Ok(Table { columns, rows })
    }

    /// The column `name`, if present.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|r| r[i]).collect())
    }
}

/// The flight-recorder header of `path` (its first line), if it is a
/// dump.
pub fn dump_header(path: &Path) -> Result<Option<pmsm_api::DumpSummary>> {
    use std::io::{BufRead, Read};
    let file =
        std::fs::File::open(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut first = String::new();
    // A first line longer than this is no dump header.
    std::io::BufReader::new(file.take(64 * 1024))
        .read_line(&mut first)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let first = first.trim_end();
    if !first.starts_with(pmsm_api::DUMP_HEADER_PREFIX) {
        return Ok(None);
    }
    match pmsm_api::DumpSummary::from_header_line(first) {
        Some(d) => Ok(Some(d)),
        None => bail!(
            "{}: its flight-recorder header does not read",
            path.display()
        ),
    }
}

fn flatten(
    prefix: &str,
    object: &serde_json::Map<String, serde_json::Value>,
    out: &mut Vec<(String, f64)>,
) {
    for (key, v) in object {
        let name = if prefix.is_empty() {
            key.clone()
        } else {
            match key.as_str() {
                "last" => prefix.to_string(),
                other => format!("{prefix}_{other}"),
            }
        };
        match v {
            serde_json::Value::Number(n) => out.push((name, n.as_f64().unwrap_or(f64::NAN))),
            serde_json::Value::Object(inner) if prefix.is_empty() => flatten(&name, inner, out),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_and_json_lines_read_to_the_same_columns() {
        let csv =
            Table::from_csv("# a note\nt_s,state,speed_rpm\n0.0,running,1.5\n5e-5,running,2.5\n")
                .unwrap();
        assert_eq!(csv.column("speed_rpm"), Some(vec![1.5, 2.5]));
        assert!(csv.column("state").unwrap()[0].is_nan());
        let jsonl = Table::from_jsonl(
            "{\"t_s\":0.0,\"speed_rpm\":{\"last\":1.5,\"min\":1.0,\"max\":2.0}}\n{\"t_s\":5e-5,\"speed_rpm\":2.5,\"te_nm\":0.1}\n",
        )
        .unwrap();
        assert_eq!(jsonl.column("t_s"), Some(vec![0.0, 5e-5]));
        assert_eq!(jsonl.column("speed_rpm"), Some(vec![1.5, 2.5]));
        assert_eq!(jsonl.column("speed_rpm_min").unwrap()[0], 1.0);
        assert!(jsonl.column("te_nm").unwrap()[0].is_nan());
    }

    #[test]
    fn ragged_or_foreign_files_are_errors() {
        assert!(Table::from_csv("a,b\n1\n").is_err());
        assert!(Table::from_csv("").is_err());
        assert!(Table::from_jsonl("{\"a\":1}\n[1]\n").is_err());
        assert!(Table::from_jsonl("{\"a\":\n").is_err());
    }
}
