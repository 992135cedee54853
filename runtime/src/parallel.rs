//! Shading across threads (feature `std`): the vertex range cut into one contiguous
//! range per thread, each shaded as one call would shade it, so the result is the
//! same bit for bit whatever the thread count.

extern crate std;

use std::thread;

use crate::error::Error;
use crate::model::{Light, Model};
use crate::table::LightTable;

/// Fewer vertices than this per thread are not worth a thread's start.
const MIN_VERTICES_PER_THREAD: usize = 1024;

/// What a shading call reads the light from.
#[derive(Debug, Clone, Copy)]
pub enum Lighting<'l> {
    /// The encoded light: any model ([`Model::shade`]).
    Light(&'l Light),
    /// The light's lookup table: coded latents ([`Model::shade_table`]).
    Table(&'l LightTable<'l>),
}

impl Model<'_> {
    /// Shades one range with `lighting`, on this thread.
    ///
    /// # Errors
    ///
    /// As [`Model::shade`], or for a table as [`Model::shade_table`].
    pub fn shade_lit(
        &self,
        lighting: Lighting<'_>,
        first_vertex: u32,
        albedo: [f32; 3],
        out: &mut [[f32; 3]],
    ) -> Result<(), Error> {
        match lighting {
            Lighting::Light(light) => self.shade(light, first_vertex, albedo, out),
            Lighting::Table(table) => self.shade_table(table, first_vertex, albedo, out),
        }
    }

    /// [`Model::shade_lit`] on up to `threads` scoped threads (this one among them),
    /// each given a contiguous range of at least 1024 vertices. Threads are started
    /// per call (tens of microseconds); an engine with its own pool hands disjoint
    /// ranges to [`Model::shade`] or [`Model::shade_table`] itself. The first range
    /// that fails gives the error.
    ///
    /// # Errors
    ///
    /// [`Error::VertexRange`] when the range runs past the model's vertices; otherwise
    /// the first failing range's error, as [`Model::shade_lit`].
    pub fn shade_parallel(
        &self,
        lighting: Lighting<'_>,
        first_vertex: u32,
        albedo: [f32; 3],
        out: &mut [[f32; 3]],
        threads: usize,
    ) -> Result<(), Error> {
        let threads = threads.clamp(1, out.len().div_ceil(MIN_VERTICES_PER_THREAD).max(1));
        if threads == 1 {
            return self.shade_lit(lighting, first_vertex, albedo, out);
        }
        let count = out.len();
        let end = (first_vertex as usize).checked_add(count).filter(|&end| end <= self.vertex_count() as usize);
        if end.is_none() {
            return Err(Error::VertexRange { first: first_vertex, count, vertex_count: self.vertex_count() });
        }
        let per_thread = count.div_ceil(threads);
        thread::scope(|scope| {
            let mut ranges = out.chunks_mut(per_thread).enumerate();
            let (_, own) = ranges.next().ok_or(Error::OutOfRange { what: "no vertices" })?;
            let others: std::vec::Vec<_> = ranges
                .map(|(i, range)| {
                    // In range of u32: the range was checked against the model's vertices.
                    let first = first_vertex + (i * per_thread) as u32;
                    scope.spawn(move || self.shade_lit(lighting, first, albedo, range))
                })
                .collect();
            let mine = self.shade_lit(lighting, first_vertex, albedo, own);
            let theirs = others
                .into_iter()
                .map(|handle| handle.join().unwrap_or(Err(Error::Unsupported { what: "a shading thread panicked" })));
            core::iter::once(mine).chain(theirs).collect::<Result<(), Error>>()
        })
    }
}
