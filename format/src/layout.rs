//! The parts nbf's binary files are built from, shared by the blob (`container`,
//! `writer`) and the trainer's data files (.bake, .envs, .ckpt): little-endian fields
//! that headers and table entries are `#[repr(C)]` structs of (read and written whole,
//! never at offset literals), tables of codes (`code_table!`), CRC-32 and alignment.
//!
//! The field types have alignment 1, so a header or entry struct has no padding and
//! is read from any byte offset of a file; they hold little-endian bytes whatever
//! the machine.

use core::ops::Range;

macro_rules! little_endian {
    ($($(#[$doc:meta])* $name:ident($ty:ty, $n:literal);)+) => {$(
        $(#[$doc])*
        #[derive(Clone, Copy, Default, PartialEq, Eq, Hash, bytemuck::Pod, bytemuck::Zeroable)]
        #[repr(transparent)]
        pub struct $name([u8; $n]);

        impl $name {
            /// The field holding `value`.
            pub const fn new(value: $ty) -> Self {
                Self(value.to_le_bytes())
            }

            /// Its value.
            pub const fn get(self) -> $ty {
                <$ty>::from_le_bytes(self.0)
            }
        }

        impl core::fmt::Debug for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                self.get().fmt(f)
            }
        }

        impl From<$ty> for $name {
            fn from(value: $ty) -> Self {
                Self::new(value)
            }
        }
    )+};
}

little_endian! {
    /// A little-endian u16 field.
    U16Le(u16, 2);
    /// A little-endian u32 field.
    U32Le(u32, 4);
    /// A little-endian u64 field.
    U64Le(u64, 8);
}

/// A code table: an enum of stored codes with its `from_code`, `code`, `name` and
/// `ALL`, from one line per code. What a file stores as a number is named once, where
/// the code is (the blob's section kinds and roles here, the data files' kinds in the
/// trainer).
#[macro_export]
macro_rules! code_table {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident: $repr:ty {
            $($(#[$doc:meta])* $variant:ident = $code:literal, $label:literal;)+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr($repr)]
        $vis enum $name {
            $($(#[$doc])* $variant = $code,)+
        }

        impl $name {
            /// Every value, in code order.
            pub const ALL: &[$name] = &[$(Self::$variant),+];

            /// Decodes a stored code; `None` for a code this version does not know.
            pub const fn from_code(code: $repr) -> Option<Self> {
                match code {
                    $($code => Some(Self::$variant),)+
                    _ => None,
                }
            }

            /// The stored code.
            pub const fn code(self) -> $repr {
                self as $repr
            }

            /// Name in messages and the specification.
            pub const fn name(self) -> &'static str {
                match self {
                    $(Self::$variant => $label,)+
                }
            }
        }
    };
}

/// Reads a header or table entry `T` at `at` of `bytes`; `None` when it does not fit.
pub fn read<T: bytemuck::Pod>(bytes: &[u8], at: usize) -> Option<T> {
    let end = at.checked_add(core::mem::size_of::<T>())?;
    Some(bytemuck::pod_read_unaligned(bytes.get(at..end)?))
}

/// The offset of the first non-zero byte of `bytes[range]` (reserved bytes must be
/// zero, so that a later version may use them); `range` past the end is cut to it.
pub fn first_nonzero(bytes: &[u8], range: Range<usize>) -> Option<usize> {
    let end = range.end.min(bytes.len());
    let start = range.start.min(end);
    bytes[start..end].iter().position(|&b| b != 0).map(|i| start + i)
}

/// CRC-32 (IEEE) of `bytes` without `skip` (the checksum field itself, or a header
/// the checksum does not cover).
pub fn crc32_without(bytes: &[u8], skip: Range<usize>) -> u32 {
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(bytes.get(..skip.start).unwrap_or(bytes));
    hasher.update(bytes.get(skip.end..).unwrap_or(&[]));
    hasher.finalize()
}

/// `value` rounded up to a multiple of `align` (a power of two); `None` on overflow.
pub const fn align_up(value: u64, align: u64) -> Option<u64> {
    match value.checked_add(align - 1) {
        Some(v) => Some(v & !(align - 1)),
        None => None,
    }
}

#[cfg(test)]
#[allow(unreachable_pub)]
mod tests {
    use super::*;

    #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
    #[repr(C)]
    struct Entry {
        kind: U16Le,
        flag: u8,
        reserved: u8,
        len: U64Le,
    }

    #[test]
    fn fields_are_little_endian_and_structs_have_no_padding() {
        assert_eq!(core::mem::size_of::<Entry>(), 12);
        assert_eq!(core::mem::align_of::<Entry>(), 1);
        let bytes = [9, 0x34, 0x12, 7, 0, 1, 0, 0, 0, 0, 0, 0, 0x80];
        let entry: Entry = read(&bytes, 1).unwrap();
        assert_eq!((entry.kind.get(), entry.flag, entry.len.get()), (0x1234, 7, 0x8000_0000_0000_0001));
        assert!(read::<Entry>(&bytes, 2).is_none());
        assert_eq!(bytemuck::bytes_of(&U32Le::new(0x0102_0304)), &[4, 3, 2, 1]);
    }

    #[test]
    fn checksums_skip_their_range_and_alignment_rounds_up() {
        let bytes = *b"abcdefgh";
        assert_eq!(crc32_without(&bytes, 2..4), crc32fast::hash(b"abefgh"));
        assert_eq!(crc32_without(&bytes, 0..8), crc32fast::hash(b""));
        assert_eq!((align_up(0, 64), align_up(1, 64), align_up(64, 64)), (Some(0), Some(64), Some(64)));
        assert_eq!(align_up(u64::MAX, 64), None);
        assert_eq!(first_nonzero(&[0, 0, 3, 0], 1..9), Some(2));
        assert_eq!(first_nonzero(&[0, 0, 3, 0], 3..4), None);
    }

    crate::code_table! {
        /// A test table.
        enum Colour: u8 {
            /// Red.
            Red = 1, "red";
            /// Blue.
            Blue = 4, "blue";
        }
    }

    #[test]
    fn a_code_table_decodes_what_it_lists() {
        assert_eq!(Colour::from_code(4), Some(Colour::Blue));
        assert_eq!(Colour::from_code(2), None);
        assert_eq!((Colour::Red.code(), Colour::Blue.name()), (1, "blue"));
        assert_eq!(Colour::ALL, &[Colour::Red, Colour::Blue]);
    }
}
