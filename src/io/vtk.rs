//! VTK XML rectilinear grids (`.vtr`) with cell data, raw appended binary, for ParaView and VisIt.
//! (No maintained Rust crate writes the XML formats: vtkio's release depends on nom 3 and
//! quick-xml 0.22, which newer compilers reject. The format itself is a page of XML.)

use crate::grid::MacGrid;
use ndarray::Array2;

/// A cell field: one value per cell, or `components` values per cell, i fastest.
pub struct CellField<'a> {
    pub name: &'a str,
    pub components: usize,
    pub values: Vec<f64>,
}

impl<'a> CellField<'a> {
    pub fn scalar(name: &'a str, a: &Array2<f64>) -> Self {
        // Column-major (i fastest) is VTK's cell order for a rectilinear grid.
        CellField {
            name,
            components: 1,
            values: a.t().iter().copied().collect(),
        }
    }
}

/// Bytes of a `.vtr` file holding `fields` on the cells of `grid`.
pub fn rectilinear(grid: &MacGrid, fields: &[CellField]) -> Vec<u8> {
    let (nx, ny) = (grid.nx, grid.ny);
    let xs: Vec<f64> = (0..=nx).map(|i| i as f64 * grid.dx).collect();
    let ys: Vec<f64> = (0..=ny).map(|j| j as f64 * grid.dy).collect();
    let zs = vec![0.0f64];
    let mut xml = String::new();
    let mut blobs: Vec<&[f64]> = Vec::new();
    let mut offset = 0usize;
    // Each appended block is a UInt64 byte count followed by the values.
    let mut array = |xml: &mut String, name: &str, comps: usize, len: usize| {
        xml.push_str(&format!(
            "        <DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"{comps}\" format=\"appended\" offset=\"{offset}\"/>\n"
        ));
        offset += 8 + 8 * len;
    };
    xml.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"RectilinearGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n");
    xml.push_str(&format!("  <RectilinearGrid WholeExtent=\"0 {nx} 0 {ny} 0 0\">\n    <Piece Extent=\"0 {nx} 0 {ny} 0 0\">\n      <CellData>\n"));
    for f in fields {
        array(&mut xml, f.name, f.components, f.values.len());
        blobs.push(&f.values);
    }
    xml.push_str("      </CellData>\n      <Coordinates>\n");
    for (name, c) in [("x", &xs), ("y", &ys), ("z", &zs)] {
        array(&mut xml, name, 1, c.len());
        blobs.push(c);
    }
    xml.push_str("      </Coordinates>\n    </Piece>\n  </RectilinearGrid>\n  <AppendedData encoding=\"raw\">\n_");
    let mut out = xml.into_bytes();
    for b in blobs {
        out.extend_from_slice(&((8 * b.len()) as u64).to_le_bytes());
        for v in b {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out.extend_from_slice(b"\n  </AppendedData>\n</VTKFile>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::YBoundary;

    #[test]
    fn offsets_point_at_each_block() {
        let g = MacGrid::new(3, 2, 3.0, 2.0, YBoundary::Walls);
        let mut a = g.zeros();
        a[[2, 1]] = 7.5;
        let bytes = rectilinear(&g, &[CellField::scalar("p", &a)]);
        let text = String::from_utf8_lossy(&bytes);
        let start = text.find("<AppendedData encoding=\"raw\">\n_").unwrap()
            + "<AppendedData encoding=\"raw\">\n_".len();
        // First block: 6 cells of p; its last value is cell (2, 1).
        let len = u64::from_le_bytes(bytes[start..start + 8].try_into().unwrap());
        assert_eq!(len, 48);
        let last = f64::from_le_bytes(bytes[start + 8 + 40..start + 48 + 8].try_into().unwrap());
        assert_eq!(last, 7.5);
        assert!(
            text.contains("Name=\"x\" NumberOfComponents=\"1\" format=\"appended\" offset=\"56\"")
        );
    }
}
