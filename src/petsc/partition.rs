//! Which rows of a distributed system this process owns.

use super::{Error, Result, Session};
use std::ops::Range;

/// A contiguous range of the global rows, made of whole blocks of `block` rows shared out as evenly
/// as possible among the ranks (rank r takes blocks r B / P .. (r + 1) B / P). For the Stokes system
/// a block is one row of cells (3 nx unknowns), so each rank owns a slab of the grid in y.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Partition {
    pub rows: Range<usize>,
    pub global: usize,
}

impl Partition {
    /// This rank's partition (the session guarantees MPI is running, so rank and size are set).
    pub fn new(_session: &Session, global: usize, block: usize) -> Result<Self> {
        Self::for_rank(global, block, super::rank(), super::size())
    }

    /// The partition of rank `rank` of `size`, without asking MPI.
    pub fn for_rank(global: usize, block: usize, rank: usize, size: usize) -> Result<Self> {
        let block = block.max(1);
        if !global.is_multiple_of(block) {
            return Err(Error::Usage(format!(
                "{global} rows are not a whole number of blocks of {block}"
            )));
        }
        let blocks = global / block;
        if blocks < size {
            return Err(Error::Usage(format!(
                "{size} MPI ranks for {blocks} blocks of rows: use at most {blocks} ranks"
            )));
        }
        let first = rank * blocks / size * block;
        let end = (rank + 1) * blocks / size * block;
        Ok(Partition {
            rows: first..end,
            global,
        })
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    pub fn owns(&self, row: usize) -> bool {
        self.rows.contains(&row)
    }

    /// This process's part of a global vector.
    pub fn local<'a>(&self, global: &'a [f64]) -> &'a [f64] {
        &global[self.rows.clone()]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_cover_the_rows_once_in_whole_blocks() {
        for size in 1..=5 {
            let mut next = 0;
            for rank in 0..size {
                let p = Partition::for_rank(3 * 7 * 11, 3 * 7, rank, size).unwrap();
                assert_eq!(p.rows.start, next);
                assert_eq!(p.rows.start % 21, 0);
                assert!(p.len() >= 21 * (11 / size));
                next = p.rows.end;
            }
            assert_eq!(next, 3 * 7 * 11);
        }
        assert!(Partition::for_rank(10, 3, 0, 1).is_err());
        assert!(Partition::for_rank(6, 3, 0, 3).is_err());
    }
}
