//! Coded latents shaded by table lookup. A coded record is a run of small codes, and
//! per lighting change each code's contribution to `y_c = z_L,c . z_T` is one of a
//! few constants: codebook level times light latent. So per light, each group of
//! consecutive codes in a cluster's record gets a table holding, for every value of
//! the group's bits, what those columns add to the three channels. Per vertex,
//! shading is then one field read and one four-lane add per group, instead of a
//! decode and three multiply-adds per code.

use core::ops::Range;

use nbf_format::quant::code_at;
use nbf_format::{Codes, DpiHead, Latents, MAX_CLUSTERS};

use crate::error::Error;
use crate::limits::MAX_LATENT;
use crate::model::{Light, Model, check_radiance};

/// Consecutive codes are read as one field of at most this many bits (a code wider
/// than this is a group of its own). Wider groups mean fewer lookups per vertex and
/// larger tables; at 6 bits the tables of the reference's models stay within a
/// core's L2 cache (`nbf inspect` prints a blob's; docs/results/runtime.md, "Coded latents by
/// the light's table").
pub const MAX_GROUP_BITS: u8 = 6;

/// One table entry: what a group's bit pattern adds to the three channels of `y`,
/// and a fourth lane of 0 so that an entry is one 16-byte add.
#[repr(C, align(16))]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct TableEntry(pub [f32; 4]);

/// A light's lookup tables for a model with coded latents, in caller-owned memory
/// ([`Model::light_table`]); shade with [`Model::shade_table`]. `Sync`: shade
/// disjoint vertex ranges from many threads.
#[derive(Debug, Clone, Copy)]
pub struct LightTable<'t> {
    entries: &'t [TableEntry],
    energy: [f32; 3],
    model: u32,
}

impl<'t> LightTable<'t> {
    /// Per-channel energy of the light it was built from.
    pub fn energy(&self) -> [f32; 3] {
        self.energy
    }

    /// The entries it reads (the caller's memory it borrows).
    pub fn entries(&self) -> &'t [TableEntry] {
        self.entries
    }
}

/// A group's field in the record and where its entries start, packed in one word
/// for the hot loop. The record is read from [`Padded`], one byte after its start,
/// as a 4-byte window that begins one byte before the field's: shifted right by
/// `shift + 4` and masked with `mask << 4`, the window is the field times 16, the
/// byte offset of its entry within the group. Bits 0-7: `shift + 4` (first, so it
/// is the shift count as it stands); 8-15: the window's byte; 16-31: `mask << 4`;
/// 32-63: the group's first entry times 16, its byte offset in the table.
#[derive(Debug, Clone, Copy, Default)]
struct Group(u64);

impl Group {
    /// The group of `bits` bits at bit `bit` of the record, its entries from `base`.
    fn new(bit: usize, bits: u8, base: usize) -> Option<Self> {
        let byte = u8::try_from(bit / 8).ok()?;
        let shift = (bit % 8) as u64 + 4;
        let mask = ((1u64 << bits) - 1) << 4;
        let offset = u32::try_from(base.checked_mul(16)?).ok()?;
        Some(Self(shift | u64::from(byte) << 8 | mask << 16 | u64::from(offset) << 32))
    }

    /// The group's first entry.
    fn base(self) -> usize {
        (self.0 >> 32) as usize / 16
    }

    /// Byte offset in the table of the entry of `record` (a [`Padded`] copy).
    #[inline(always)]
    fn entry_offset(self, record: &Padded) -> usize {
        let g = self.0;
        let byte = usize::from((g >> 8) as u8);
        let window = u32::from_le_bytes([record[byte], record[byte + 1], record[byte + 2], record[byte + 3]]);
        // `wrapping_shr` is the CPU's shift, whose count is `g`'s low bits as they stand.
        let field16 = window.wrapping_shr(g as u32) & u32::from((g >> 16) as u16);
        (g >> 32) as usize + field16 as usize
    }
}

/// A group: its first bit in the record, its width and its columns in the block.
struct Span {
    bit: usize,
    bits: u8,
    columns: Range<usize>,
}

/// The groups of one cluster's record, in record order: consecutive columns while
/// their widths sum to at most [`MAX_GROUP_BITS`], a wider column alone.
fn spans(widths: &[u8], first_bit: usize) -> impl Iterator<Item = Span> + '_ {
    let (mut k, mut bit) = (0, first_bit);
    core::iter::from_fn(move || {
        let start = k;
        let (first, mut bits) = (bit, 0u8);
        while let Some(&w) = widths.get(k) {
            if k > start && bits + w > MAX_GROUP_BITS {
                break;
            }
            bits += w;
            k += 1;
        }
        bit += usize::from(bits);
        (k > start).then_some(Span { bit: first, bits, columns: start..k })
    })
}

/// The widths of cluster `c`'s block.
fn cluster_widths<'c>(codes: &Codes<'c>, c: usize) -> Option<&'c [u8]> {
    codes.widths.get(c.checked_mul(codes.block)?..c.checked_add(1)?.checked_mul(codes.block)?)
}

/// The model's coded latents, or why there are none.
fn coded<'m, 'a>(model: &'m Model<'a>) -> Result<&'m Codes<'a>, Error> {
    match model.blob().latents() {
        Latents::Coded { codes, .. } if model.head() == DpiHead::DotProduct => Ok(codes),
        _ => Err(Error::Unsupported { what: "light tables: a model with coded latents and no DPI layers" }),
    }
}

/// Entries of the light table of coded latents `codes` ([`Model::light_table_len`]
/// for a parsed model; `nbf inspect` prints it for any blob).
pub fn table_len(codes: &Codes<'_>) -> usize {
    let first_bit = usize::from(codes.cluster_bits());
    (0..codes.clusters)
        .filter_map(|c| cluster_widths(codes, c))
        .flat_map(|widths| spans(widths, first_bit))
        .map(|span| 1usize << span.bits)
        .sum()
}

/// Records of at most this many bytes are read from a zero-padded copy (every field
/// read in bounds without a check); longer ones field by field.
const FAST_RECORD: usize = 64;

/// A record's copy from byte 1 on, long enough that a four-byte window at any `u8`
/// byte is in bounds.
type Padded = [u8; 260];

impl Model<'_> {
    /// Entries of this model's light table (what [`Model::light_table`] fills), 0 for
    /// a model without coded latents.
    pub fn light_table_len(&self) -> usize {
        coded(self).map_or(0, table_len)
    }

    /// Builds `light`'s lookup tables into `entries` (exactly
    /// [`Model::light_table_len`] long): once per lighting change, about as much work
    /// as shading a few hundred vertices the slow way. Results equal
    /// [`Model::shade`]'s up to f32 rounding: the same products, summed in another order.
    ///
    /// # Errors
    ///
    /// [`Error::LightMismatch`] when another model encoded `light`;
    /// [`Error::Unsupported`] for a model without coded latents or with DPI layers;
    /// [`Error::WrongLength`] when `entries` is not [`Model::light_table_len`] long.
    pub fn light_table<'t>(&self, light: &Light, entries: &'t mut [TableEntry]) -> Result<LightTable<'t>, Error> {
        self.check_light(light)?;
        let codes = coded(self)?;
        let expected = self.light_table_len();
        if entries.len() != expected {
            return Err(Error::WrongLength { expected, actual: entries.len() });
        }
        let fail = || Error::Unsupported { what: "light tables: codebook or latents out of range" };
        let first_bit = usize::from(codes.cluster_bits());
        let mut base = 0;
        for c in 0..codes.clusters {
            let widths = cluster_widths(codes, c).ok_or_else(fail)?;
            let columns = c * codes.block;
            let mut level = *codes.cluster_base.get(c).ok_or_else(fail)?;
            for span in spans(widths, first_bit) {
                let size = 1usize << span.bits;
                let group = entries.get_mut(base..base + size).ok_or_else(fail)?;
                // Column by column, doubling: with the patterns of the columns so far
                // in `group[..filled]`, column k's code `q` (the next `w` bits) adds its
                // share to each, at `q * filled + p`. Two adds per entry in all, not one
                // multiply-add per column.
                group[0] = TableEntry::default();
                let mut filled = 1;
                for k in span.columns.clone() {
                    let w = widths[k];
                    let latent = light.latent.each_ref().map(|l| l.get(columns + k).copied());
                    let [Some(r), Some(g), Some(b)] = latent else { return Err(fail()) };
                    for q in (0..1usize << w).rev() {
                        let value = *codes.codebook.get(level + q).ok_or_else(fail)?;
                        let share = [value * r, value * g, value * b];
                        for p in 0..filled {
                            let TableEntry([x, y, z, _]) = group[p];
                            group[q * filled + p] = TableEntry([x + share[0], y + share[1], z + share[2], 0.0]);
                        }
                    }
                    filled <<= w;
                    level += 1 << w;
                }
                base += size;
            }
        }
        Ok(LightTable { entries, energy: light.energy(), model: self.id() })
    }

    /// [`Model::shade`] for a coded model, by table lookup: radiance of vertices
    /// `first_vertex .. first_vertex + out.len()` under the light `table` was built
    /// from. Runs on a 32 KB stack, no heap.
    ///
    /// # Errors
    ///
    /// [`Error::LightMismatch`] when `table` was built for another model;
    /// [`Error::Unsupported`] for a model without coded latents; as [`Model::shade`]
    /// for the vertex range and the albedo.
    #[allow(unsafe_code)]
    pub fn shade_table(
        &self,
        table: &LightTable<'_>,
        first_vertex: u32,
        albedo: [f32; 3],
        out: &mut [[f32; 3]],
    ) -> Result<(), Error> {
        if table.model != self.id() {
            return Err(Error::LightMismatch);
        }
        let radiance_scale = self.check_shade_range(table.energy, first_vertex, albedo, out.len())?;
        let codes = coded(self)?;
        let fail = || Error::Unsupported { what: "light tables: records out of range" };
        // Every cluster's groups, laid out as `light_table` laid out the entries.
        let mut groups = [Group::default(); MAX_LATENT];
        let mut starts = [0usize; MAX_CLUSTERS + 1];
        let (first_bit, mut count, mut base) = (usize::from(codes.cluster_bits()), 0, 0);
        let fast = codes.record_len <= FAST_RECORD;
        for c in 0..codes.clusters {
            for span in spans(cluster_widths(codes, c).ok_or_else(fail)?, first_bit) {
                // Long records keep only the base (their fields are read by `code_at`).
                let bit = if fast { span.bit } else { 0 };
                *groups.get_mut(count).ok_or_else(fail)? = Group::new(bit, span.bits, base).ok_or_else(fail)?;
                base += 1 << span.bits;
                count += 1;
            }
            *starts.get_mut(c + 1).ok_or_else(fail)? = count;
        }
        if base != table.entries.len() {
            return Err(Error::LightMismatch);
        }
        let cluster_mask = (1usize << codes.cluster_bits()) - 1;
        let mut padded: Padded = [0; 260];
        for (v, radiance) in out.iter_mut().enumerate() {
            let record = codes.record(first_vertex as usize + v).ok_or_else(fail)?;
            let y = if fast {
                // Bytes past the record stay 0 from one vertex to the next.
                match <&[u8; FAST_RECORD]>::try_from(record) {
                    Ok(full) => padded[1..=FAST_RECORD].copy_from_slice(full),
                    Err(_) => padded.get_mut(1..=record.len()).ok_or_else(fail)?.copy_from_slice(record),
                }
                let c = usize::from(padded[1]) & cluster_mask;
                let groups = groups.get(starts[c]..starts[c + 1]).ok_or_else(fail)?;
                // SAFETY: the groups' `2^bits` entries tile `0..base`, and `base` is the
                // table's length (checked above).
                unsafe { sum_groups(groups, &padded, table.entries) }
            } else {
                // Long records (no shipped recipe writes them): field by field, checked.
                let c = code_at(record, 0, codes.cluster_bits()).ok_or_else(fail)? as usize;
                let mut y = [0.0; 3];
                let group = groups.get(starts[c]..starts[c + 1]).ok_or_else(fail)?;
                for (g, span) in group.iter().zip(spans(cluster_widths(codes, c).ok_or_else(fail)?, first_bit)) {
                    let code = code_at(record, span.bit, span.bits).ok_or_else(fail)? as usize;
                    let entry = table.entries.get(g.base() + code).ok_or_else(fail)?;
                    for ch in 0..3 {
                        y[ch] += entry.0[ch];
                    }
                }
                y
            };
            *radiance = core::array::from_fn(|c| radiance_scale[c] * y[c]);
        }
        check_radiance(out)
    }
}

/// `y` of one record: four independent sums (one add's latency would otherwise
/// bound the loop), each entry one four-lane add. Not inlined: the loop keeps its
/// place relative to the function's aligned start, whatever code grows around it.
///
/// # Safety
/// Every group's entries (`2^bits` from its offset) lie inside `entries`.
#[inline(never)]
#[allow(unsafe_code)]
unsafe fn sum_groups(groups: &[Group], record: &Padded, entries: &[TableEntry]) -> [f32; 3] {
    let lookup = |g: &Group| {
        let offset = g.entry_offset(record);
        debug_assert!(offset.is_multiple_of(16) && offset / 16 < entries.len());
        // SAFETY: the field is below `2^bits`, so the offset is a multiple of 16 inside
        // the group's entries, which the caller promises are inside `entries`.
        unsafe { entries.as_ptr().cast::<u8>().add(offset).cast::<TableEntry>().read() }
    };
    let mut acc = [Lanes::zero(); 4];
    let quads = groups.chunks_exact(4);
    let rest = quads.remainder();
    for quad in quads {
        for (a, g) in acc.iter_mut().zip(quad) {
            *a = a.add(lookup(g));
        }
    }
    for g in rest {
        acc[0] = acc[0].add(lookup(g));
    }
    acc[0].add_lanes(acc[1]).add_lanes(acc[2].add_lanes(acc[3])).rgb()
}

/// Four f32 lanes: one SSE register on x86-64 (all of whose CPUs have SSE2), so
/// that an entry is one aligned load and one add.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Lanes(core::arch::x86_64::__m128);

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
impl Lanes {
    #[inline(always)]
    fn zero() -> Self {
        Self(bytemuck::cast([0.0f32; 4]))
    }

    #[inline(always)]
    fn add(self, entry: TableEntry) -> Self {
        self.add_lanes(Self(bytemuck::cast(entry.0)))
    }

    #[inline(always)]
    fn add_lanes(self, other: Self) -> Self {
        // SAFETY: SSE is part of every x86-64 CPU (the target's baseline).
        Self(unsafe { core::arch::x86_64::_mm_add_ps(self.0, other.0) })
    }

    #[inline(always)]
    fn rgb(self) -> [f32; 3] {
        let [r, g, b, _]: [f32; 4] = bytemuck::cast(self.0);
        [r, g, b]
    }
}

/// Four f32 lanes, portable.
#[cfg(not(target_arch = "x86_64"))]
#[derive(Clone, Copy)]
struct Lanes([f32; 4]);

#[cfg(not(target_arch = "x86_64"))]
impl Lanes {
    #[inline(always)]
    fn zero() -> Self {
        Self([0.0; 4])
    }

    #[inline(always)]
    fn add(self, entry: TableEntry) -> Self {
        self.add_lanes(Self(entry.0))
    }

    #[inline(always)]
    fn add_lanes(self, other: Self) -> Self {
        Self(core::array::from_fn(|i| self.0[i] + other.0[i]))
    }

    #[inline(always)]
    fn rgb(self) -> [f32; 3] {
        [self.0[0], self.0[1], self.0[2]]
    }
}
