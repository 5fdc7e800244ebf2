//! checkpoint.json: the full state of a soft run, from which `softbed run --restart` goes on.

use crate::error::{Error, Result};
use crate::grid::MacGrid;
use crate::io;
use crate::physics::refmap::{ReferenceMap, Sheet};
use crate::physics::solid::{BField, Interior};
use crate::physics::stokes::Flow;
use crate::stepper::{HistoryRow, State};
use ndarray::Array2;
use std::path::Path;

/// A field in unknown order (i fastest), serialised as it is read, without a copy.
struct Flat<'a>(&'a Array2<f64>);

impl serde::Serialize for Flat<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        // Non-finite values (undefined displacements far in the fluid are NaN) become null.
        s.collect_seq(self.0.t().iter())
    }
}

/// The layout of the checkpoints this build writes. A checkpoint without `format_version` has the
/// layout of version 1 (it was written before the field existed); one of a later version is
/// refused, naming both versions. Version 2 holds the reference map as `map_sheets`, one entry
/// per sheet of bodies; version 1 held one map (`map_dx`, `map_dy`, `map_solid`), read as one
/// sheet.
pub const CHECKPOINT_VERSION: u64 = 2;

/// What a checkpoint holds; see `write_checkpoint`.
#[derive(serde::Serialize)]
struct CheckpointDoc<'a> {
    format: &'static str,
    format_version: u64,
    scene: &'a str,
    t: f64,
    step: usize,
    dt: f64,
    cells_x: usize,
    cells_y: usize,
    u: Flat<'a>,
    v: Flat<'a>,
    p: Flat<'a>,
    phi: Flat<'a>,
    b_xx: Flat<'a>,
    b_xy: Flat<'a>,
    b_yy: Flat<'a>,
    /// B_xy at the nodes, cells_x x (cells_y + 1), i fastest (absent when the shear lives at the centres).
    #[serde(skip_serializing_if = "Option::is_none")]
    b_xy_node: Option<Flat<'a>>,
    /// 1 where a cell (`interior`) or node (`interior_node`, as b_xy_node) is held as solid
    /// interior by the band extension, else 0 (absent before it first ran).
    #[serde(skip_serializing_if = "Option::is_none")]
    interior: Option<Flat<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    interior_node: Option<Flat<'a>>,
    history: &'a [HistoryRow],
    /// The reference map's sheets (absent without the map).
    #[serde(skip_serializing_if = "Option::is_none")]
    map_sheets: Option<Vec<SheetDoc<'a>>>,
}

/// One sheet of the map: d (NaN, written null, where undefined) and the material cells (1 or 0).
#[derive(serde::Serialize)]
struct SheetDoc<'a> {
    dx: Flat<'a>,
    dy: Flat<'a>,
    solid: Flat<'a>,
}

/// The full state as JSON: the scene as run (TOML), time, step, dt, grid size, every field in
/// unknown order (i fastest), and the history so far; `softbed run --restart DIR` continues from it.
/// Streamed to the file (atomically), so writing it costs no copy of the state.
pub fn write_checkpoint(
    path: &Path,
    state: &State,
    grid: &MacGrid,
    scene_toml: &str,
    history: &[HistoryRow],
) -> Result<()> {
    let masks: Option<Vec<Array2<f64>>> = state.map.as_ref().map(|m| {
        m.sheets
            .iter()
            .map(|s| s.solid.mapv(|s| if s { 1.0 } else { 0.0 }))
            .collect()
    });
    let map_sheets = state.map.as_ref().zip(masks.as_ref()).map(|(m, masks)| {
        m.sheets
            .iter()
            .zip(masks)
            .map(|(s, solid)| SheetDoc {
                dx: Flat(&s.dx),
                dy: Flat(&s.dy),
                solid: Flat(solid),
            })
            .collect()
    });
    let doc = CheckpointDoc {
        format: "softbed checkpoint",
        format_version: CHECKPOINT_VERSION,
        scene: scene_toml,
        t: state.t,
        step: state.step,
        dt: state.dt,
        cells_x: grid.nx,
        cells_y: grid.ny,
        u: Flat(&state.flow.u),
        v: Flat(&state.flow.v),
        p: Flat(&state.flow.p),
        phi: Flat(&state.phi),
        b_xx: Flat(&state.b.xx),
        b_xy: Flat(&state.b.xy),
        b_yy: Flat(&state.b.yy),
        b_xy_node: state.b.node_xy.as_ref().map(Flat),
        interior: state.b.interior.as_ref().map(|h| Flat(&h.cells)),
        interior_node: state.b.interior.as_ref().map(|h| Flat(&h.nodes)),
        history,
        map_sheets,
    };
    io::write_atomic_with(path, |w| {
        serde_json::to_writer(&mut *w, &doc).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })
}

/// A checkpoint written by `write_checkpoint`: the scene text, the state and the history.
pub fn read_checkpoint(path: &Path) -> Result<(String, State, Vec<HistoryRow>)> {
    let bad = |what: &str| {
        Error::Usage(format!(
            "{}: not a softbed checkpoint ({what})",
            path.display()
        ))
    };
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(&e.to_string()))?;
    let version = match doc.get("format_version") {
        None => {
            eprintln!(
                "warning: {}: no format_version; read as version 1, the layout of the checkpoints written before the field existed",
                path.display()
            );
            1
        }
        Some(v) => v
            .as_u64()
            .ok_or_else(|| bad("format_version is not a whole number"))?,
    };
    if version > CHECKPOINT_VERSION {
        return Err(Error::Usage(format!(
            "{}: checkpoint format_version {version} is newer than this build reads (up to {CHECKPOINT_VERSION}): restart it with the softbed that wrote it",
            path.display()
        )));
    }
    let nx = doc["cells_x"].as_u64().ok_or_else(|| bad("cells_x"))? as usize;
    let ny = doc["cells_y"].as_u64().ok_or_else(|| bad("cells_y"))? as usize;
    let field_of = |doc: &serde_json::Value, name: &str, nx: usize, ny: usize| {
        let v: Vec<f64> = doc[name]
            .as_array()
            .ok_or_else(|| bad(name))?
            .iter()
            .map(|x| x.as_f64().unwrap_or(f64::NAN))
            .collect();
        if v.len() != nx * ny {
            return Err(bad(&format!(
                "{name} has {} values, not {}",
                v.len(),
                nx * ny
            )));
        }
        // Stored i fastest: as an (ny, nx) row-major array, transposed to (nx, ny).
        Ok(Array2::from_shape_vec((ny, nx), v)
            .map_err(|e| bad(&e.to_string()))?
            .reversed_axes())
    };
    let field_sized = |name: &str, nx: usize, ny: usize| field_of(&doc, name, nx, ny);
    let field = |name: &str| field_sized(name, nx, ny);
    let sheet = |doc: &serde_json::Value, prefix: &str| -> Result<Sheet> {
        Ok(Sheet {
            dx: field_of(doc, &format!("{prefix}dx"), nx, ny)?,
            dy: field_of(doc, &format!("{prefix}dy"), nx, ny)?,
            solid: field_of(doc, &format!("{prefix}solid"), nx, ny)?.mapv(|s| s > 0.5),
            // Derived from the map once the bodies are known (`ReferenceMap::refresh`).
            fraction: Array2::zeros((nx, ny)),
            distance: Array2::from_elem((nx, ny), f64::NAN),
        })
    };
    let map = match (doc.get("map_sheets"), doc.get("map_dx")) {
        (Some(sheets), _) => Some(ReferenceMap {
            sheets: sheets
                .as_array()
                .ok_or_else(|| bad("map_sheets is not a list"))?
                .iter()
                .map(|s| sheet(s, ""))
                .collect::<Result<_>>()?,
        }),
        (None, Some(_)) => Some(ReferenceMap {
            sheets: vec![sheet(&doc, "map_")?],
        }),
        (None, None) => None,
    };
    let state = State {
        t: doc["t"].as_f64().ok_or_else(|| bad("t"))?,
        step: doc["step"].as_u64().ok_or_else(|| bad("step"))? as usize,
        dt: doc["dt"].as_f64().ok_or_else(|| bad("dt"))?,
        flow: Flow {
            u: field("u")?,
            v: field("v")?,
            p: field("p")?,
        },
        phi: field("phi")?,
        b: BField {
            xx: field("b_xx")?,
            xy: field("b_xy")?,
            yy: field("b_yy")?,
            node_xy: if doc.get("b_xy_node").is_some() {
                Some(field_sized("b_xy_node", nx, ny + 1)?)
            } else {
                None
            },
            interior: if doc.get("interior").is_some() {
                Some(Interior {
                    cells: field("interior")?,
                    nodes: field_sized("interior_node", nx, ny + 1)?,
                })
            } else {
                None
            },
        },
        map,
    };
    let history: Vec<HistoryRow> =
        serde_json::from_value(doc["history"].clone()).map_err(|e| bad(&e.to_string()))?;
    let scene = doc["scene"]
        .as_str()
        .ok_or_else(|| bad("scene"))?
        .to_string();
    Ok((scene, state, history))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_names_its_format_version_and_one_from_a_newer_build_is_refused() {
        let grid = MacGrid::new(3, 2, 1.0, 1.0, crate::grid::YBoundary::Walls);
        let state = State {
            t: 0.25,
            step: 3,
            dt: 0.1,
            flow: Flow {
                u: grid.filled(0.5),
                v: grid.zeros(),
                p: grid.zeros(),
            },
            phi: grid.filled(1.0),
            b: BField::identity(&grid),
            map: None,
        };
        let dir = std::env::temp_dir().join(format!("softbed-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("checkpoint.json");
        write_checkpoint(&path, &state, &grid, "[domain]\n", &[]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let mut doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(doc["format_version"], CHECKPOINT_VERSION);
        let (_, back, _) = read_checkpoint(&path).unwrap();
        assert_eq!((back.step, back.flow.u), (3, grid.filled(0.5)));
        // Without the field: the first layout, read as before.
        doc.as_object_mut().unwrap().remove("format_version");
        std::fs::write(&path, doc.to_string()).unwrap();
        assert_eq!(read_checkpoint(&path).unwrap().1.step, 3);
        doc["format_version"] = (CHECKPOINT_VERSION + 1).into();
        std::fs::write(&path, doc.to_string()).unwrap();
        let e = read_checkpoint(&path).unwrap_err().to_string();
        let newer = format!("format_version {} is newer", CHECKPOINT_VERSION + 1);
        let reads = format!("up to {CHECKPOINT_VERSION}");
        assert!(e.contains(&newer) && e.contains(&reads), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
