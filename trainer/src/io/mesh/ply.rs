//! Stanford PLY, ASCII and binary (both byte orders): the `vertex` element's x, y, z
//! (and nx, ny, nz when present) and the `face` element's index list. Other elements
//! and properties are read past.

use anyhow::{Context as _, bail};
use glam::Vec3;

use super::RawMesh;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Encoding {
    Ascii,
    Little,
    Big,
}

#[derive(Debug, Clone, Copy)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> anyhow::Result<Self> {
        Ok(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            other => bail!("unknown property type {other:?}"),
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }
}

#[derive(Debug)]
enum Property {
    Scalar(String, Scalar),
    List(String, Scalar, Scalar),
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

/// Reads values one at a time from the body, in either encoding.
struct Body<'a> {
    bytes: &'a [u8],
    at: usize,
    encoding: Encoding,
}

impl Body<'_> {
    fn next(&mut self, ty: Scalar) -> anyhow::Result<f64> {
        if self.encoding == Encoding::Ascii {
            while self.bytes.get(self.at).is_some_and(|b| b.is_ascii_whitespace()) {
                self.at += 1;
            }
            let start = self.at;
            while self.bytes.get(self.at).is_some_and(|b| !b.is_ascii_whitespace()) {
                self.at += 1;
            }
            let token = std::str::from_utf8(&self.bytes[start..self.at]).context("non-ASCII value")?;
            if token.is_empty() {
                bail!("the file ends early");
            }
            return token.parse::<f64>().with_context(|| format!("bad number {token:?}"));
        }
        let raw = self.bytes.get(self.at..self.at + ty.size()).context("the file ends early")?;
        self.at += ty.size();
        let mut b = [0u8; 8];
        b[..raw.len()].copy_from_slice(raw);
        if self.encoding == Encoding::Big {
            b[..raw.len()].reverse();
        }
        Ok(match ty {
            Scalar::I8 => f64::from(b[0] as i8),
            Scalar::U8 => f64::from(b[0]),
            Scalar::I16 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            Scalar::U16 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            Scalar::I32 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::U32 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F32 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            Scalar::F64 => f64::from_le_bytes(b),
        })
    }
}

pub(crate) fn parse(bytes: &[u8]) -> anyhow::Result<RawMesh> {
    let (encoding, elements, start) = parse_header(bytes)?;
    let mut body = Body { bytes, at: start, encoding };
    let mut mesh = RawMesh::default();
    for element in &elements {
        read_element(element, &mut body, &mut mesh)?;
    }
    if mesh.positions.is_empty() {
        bail!("no vertex element");
    }
    Ok(mesh)
}

/// The header: the body's encoding, its elements, and where the body starts.
fn parse_header(bytes: &[u8]) -> anyhow::Result<(Encoding, Vec<Element>, usize)> {
    let header_end = find(bytes, b"end_header").context("no end_header: not a PLY file")?;
    let header = std::str::from_utf8(&bytes[..header_end]).context("the header is not ASCII")?;
    let mut lines = header.lines();
    if lines.next().map(str::trim) != Some("ply") {
        bail!("the file does not start with \"ply\"");
    }
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let tokens: Vec<&str> = line.split_whitespace().collect();
        match tokens.as_slice() {
            ["format", "ascii", _] => encoding = Some(Encoding::Ascii),
            ["format", "binary_little_endian", _] => encoding = Some(Encoding::Little),
            ["format", "binary_big_endian", _] => encoding = Some(Encoding::Big),
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count.parse().with_context(|| format!("bad element count {count:?}"))?,
                properties: Vec::new(),
            }),
            ["property", "list", count, item, name] => elements
                .last_mut()
                .context("property before any element")?
                .properties
                .push(Property::List(name.to_string(), Scalar::parse(count)?, Scalar::parse(item)?)),
            ["property", ty, name] => elements
                .last_mut()
                .context("property before any element")?
                .properties
                .push(Property::Scalar(name.to_string(), Scalar::parse(ty)?)),
            ["comment", ..] | ["obj_info", ..] | [] => {}
            other => bail!("unknown header line {:?}", other.join(" ")),
        }
    }
    let encoding = encoding.context("the header has no format line")?;
    // The body starts after "end_header" and its line break.
    let mut start = header_end + "end_header".len();
    if bytes.get(start) == Some(&b'\r') {
        start += 1;
    }
    if bytes.get(start) == Some(&b'\n') {
        start += 1;
    }
    Ok((encoding, elements, start))
}

/// Every item of `element`: vertices' positions and normals, faces' index lists; any
/// other element or property is read past.
fn read_element(element: &Element, body: &mut Body<'_>, mesh: &mut RawMesh) -> anyhow::Result<()> {
    if element.count > body.bytes.len() {
        bail!("element {} claims {} items, more than the file can hold", element.name, element.count);
    }
    let is_vertex = element.name == "vertex";
    let is_face = element.name == "face";
    let has_normals = ["nx", "ny", "nz"]
        .iter()
        .all(|n| element.properties.iter().any(|p| matches!(p, Property::Scalar(name, _) if name == n)));
    if is_vertex {
        mesh.positions.reserve(element.count);
        if has_normals {
            mesh.normals = Some(Vec::with_capacity(element.count));
        }
    }
    for item in 0..element.count {
        let (mut p, mut n) = ([0.0f32; 3], [0.0f32; 3]);
        for property in &element.properties {
            match property {
                Property::Scalar(name, ty) => {
                    let v = body.next(*ty).with_context(|| format!("{} {item}", element.name))? as f32;
                    match name.as_str() {
                        "x" => p[0] = v,
                        "y" => p[1] = v,
                        "z" => p[2] = v,
                        "nx" => n[0] = v,
                        "ny" => n[1] = v,
                        "nz" => n[2] = v,
                        _ => {}
                    }
                }
                Property::List(name, count_ty, item_ty) => {
                    let count = body.next(*count_ty).with_context(|| format!("{} {item}", element.name))?;
                    if !(0.0..=1024.0).contains(&count) {
                        bail!("{} {item}: list of {count} values", element.name);
                    }
                    let values: Vec<f64> = (0..count as usize)
                        .map(|_| body.next(*item_ty))
                        .collect::<anyhow::Result<_>>()
                        .with_context(|| format!("{} {item}", element.name))?;
                    if is_face && (name == "vertex_indices" || name == "vertex_index") {
                        if let Some(bad) = values.iter().find(|v| **v < 0.0 || **v > f64::from(u32::MAX)) {
                            bail!("face {item} has index {bad}");
                        }
                        mesh.polygons.push(values.iter().map(|&v| v as u32).collect());
                    }
                }
            }
        }
        if is_vertex {
            mesh.positions.push(Vec3::from_array(p));
            if let Some(normals) = &mut mesh.normals {
                normals.push(Vec3::from_array(n));
            }
        }
    }
    Ok(())
}

fn find(haystack: &[u8], needle: &[u8]) -> Option<usize> {
    haystack.windows(needle.len()).take(1 << 16).position(|w| w == needle)
}
