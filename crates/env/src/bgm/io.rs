//! Initial states and SMC pulse trains in the CSV format of `tests/fixtures/bgm/`: a header
//! line, then one row of comma-separated numbers per line. Every error names the file and
//! the line. The `parse_*` functions take the text and a name for it; `load_*` read a file.

use std::path::Path;

use super::inputs::{InitialState, SmcPulses};
use crate::{CsvProblem, EnvError};

/// The header of an initial-state file: one row per neuron.
pub const INITIAL_STATE_HEADER: [&str; 5] = ["v_th", "v_stn", "v_gpe", "v_gpi", "r_gpe"];
/// The header of an SMC file: one onset (ms) per row.
pub const SMC_HEADER: [&str; 1] = ["onset_ms"];

/// Parses an initial state (header `v_th,v_stn,v_gpe,v_gpi,r_gpe`); `source` names the text
/// in errors.
pub fn parse_initial_state(text: &str, source: &str) -> Result<InitialState, EnvError> {
    let table = parse_table(text, source, &INITIAL_STATE_HEADER)?;
    if table.rows.is_empty() {
        return Err(csv_error(source, table.header_line, CsvProblem::NoRows));
    }
    let column = |index: usize| table.rows.iter().map(|row| row[index]).collect();
    InitialState::new(column(0), column(1), column(2), column(3), column(4))
}

/// Parses SMC pulse onsets (header `onset_ms`), which must be non-negative and strictly
/// increasing; `source` names the text in errors.
pub fn parse_smc_pulses(text: &str, source: &str) -> Result<SmcPulses, EnvError> {
    let table = parse_table(text, source, &SMC_HEADER)?;
    let onsets_ms = table.rows.iter().map(|row| row[0]).collect();
    SmcPulses::new(onsets_ms).map_err(|error| match error {
        EnvError::SmcOnsetNotIncreasing {
            index,
            previous_ms,
            onset_ms,
        } => csv_error(
            source,
            table.row_lines[index],
            CsvProblem::OnsetNotIncreasing {
                previous_ms,
                onset_ms,
            },
        ),
        EnvError::SmcOnsetOutOfRange { index, onset_ms } => csv_error(
            source,
            table.row_lines[index],
            CsvProblem::OnsetNegative { onset_ms },
        ),
        other => other,
    })
}

/// Reads and parses an initial-state file.
pub fn load_initial_state(path: &Path) -> Result<InitialState, EnvError> {
    parse_initial_state(&read(path)?, &path.display().to_string())
}

/// Reads and parses an SMC pulse file.
pub fn load_smc_pulses(path: &Path) -> Result<SmcPulses, EnvError> {
    parse_smc_pulses(&read(path)?, &path.display().to_string())
}

fn read(path: &Path) -> Result<String, EnvError> {
    std::fs::read_to_string(path).map_err(|error| EnvError::ReadFile {
        file: path.display().to_string(),
        message: error.to_string(),
    })
}

fn csv_error(source: &str, line: usize, problem: CsvProblem) -> EnvError {
    EnvError::Csv {
        file: source.to_string(),
        line,
        problem,
    }
}

/// The numbers of a CSV file with a known header, and the (1-based) line of each row.
struct Table {
    header_line: usize,
    rows: Vec<Vec<f64>>,
    row_lines: Vec<usize>,
}

/// Blank lines are skipped; cells may be padded with spaces; every number must be finite.
fn parse_table(text: &str, source: &str, header: &[&str]) -> Result<Table, EnvError> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(index, line)| (index + 1, line.trim()))
        .filter(|(_, line)| !line.is_empty());
    let Some((header_line, found_header)) = lines.next() else {
        return Err(csv_error(source, 1, CsvProblem::NoRows));
    };
    let expected_header = header.join(",");
    let found_cells: Vec<&str> = found_header.split(',').map(str::trim).collect();
    if found_cells != header {
        return Err(csv_error(
            source,
            header_line,
            CsvProblem::Header {
                expected: expected_header,
                found: found_header.to_string(),
            },
        ));
    }
    let mut table = Table {
        header_line,
        rows: Vec::new(),
        row_lines: Vec::new(),
    };
    for (line_number, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != header.len() {
            return Err(csv_error(
                source,
                line_number,
                CsvProblem::ColumnCount {
                    expected: header.len(),
                    found: cells.len(),
                },
            ));
        }
        let row = cells
            .iter()
            .zip(header)
            .map(|(cell, column)| {
                let problem = match cell.parse::<f64>() {
                    Ok(value) if value.is_finite() => return Ok(value),
                    Ok(value) => CsvProblem::NotFinite {
                        column: column.to_string(),
                        value,
                    },
                    Err(_) => CsvProblem::NotANumber {
                        column: column.to_string(),
                        text: cell.to_string(),
                    },
                };
                Err(csv_error(source, line_number, problem))
            })
            .collect::<Result<Vec<f64>, EnvError>>()?;
        table.rows.push(row);
        table.row_lines.push(line_number);
    }
    Ok(table)
}
