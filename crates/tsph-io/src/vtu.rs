//! The VTK XML `.vtu` writer of the frames.
//!
//! Written by hand over vtkio's model ([`crate::output::frame_model`]
//! builds it): vtkio's writer starts a new zlib encoder for every 32 KiB
//! block, and setting one up zeroes a few hundred KiB, so that zeroing,
//! not the compression, was 30 % of a run that writes frames (perf, a
//! 150 × 150 shear band with 30 frames). Here one `flate2::Compress` per
//! thread lives for the run and is reset between blocks (its output is that of a fresh
//! encoder), and the blocks of a large array are compressed in parallel. The file is the
//! same format vtkio wrote and VTK reads: inline `binary` data arrays,
//! zlib-compressed in 32 KiB blocks behind a `UInt64` block header, the
//! header and the blocks each base64-encoded
//! (<https://docs.vtk.org/en/latest/design_documents/VTKFileFormats.html>).
//! flate2 deflates through its `zlib-rs` backend (the workspace's
//! Cargo.toml says why): standard zlib streams, 3.2 × faster than
//! miniz_oxide on a 10⁶-particle 2D frame (`tsph bench`'s `frame`).

use base64::Engine;
use base64::engine::general_purpose::STANDARD;
use rayon::prelude::*;
use vtkio::model::{Attribute, CellType, DataSet, ElementType, IOBuffer, VertexNumbers, Vtk};

/// Bytes of data per compressed block (VTK's default).
const BLOCK: usize = 32 * 1024;

/// The zlib level of a run's frames, 0 (stored, no compression) to 9
/// (smallest). Every level writes standard zlib streams that VTK and
/// ParaView read; the level trades a frame's bytes against its encoding
/// time (`tsph bench --frame-compression`, README "Performance").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Level(u32);

impl Level {
    /// The default, 6 (vtkio's, as before). Level 1 was measured against
    /// it on the same state, a 707 × 1414 shear band's three frames over
    /// 14 steps: 1.6 × the bytes (26.8–31.3 against 16.4–20.3 MB a frame)
    /// for about 0.8 s less a frame (the run's wall time 10.0 against
    /// 12.4 s), the data read back equal.
    pub const DEFAULT: Self = Self(6);

    /// The level `n`, `None` unless `n ≤ 9`.
    pub fn new(n: u32) -> Option<Self> {
        (n <= 9).then_some(Self(n))
    }

    /// The zlib level (0…9).
    pub fn get(self) -> u32 {
        self.0
    }
}

impl Default for Level {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Why a model cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum VtuError {
    /// The model is not one this writer knows (a single inline
    /// unstructured-grid piece with `f64` points and point data).
    #[error("not a frame this writer knows: {0}")]
    Unsupported(&'static str),
    /// zlib failed.
    #[error("compression: {0}")]
    Compress(String),
}

/// The bytes of `values` in little-endian order (8 bytes each), written
/// into one buffer.
fn le_bytes<T: Copy>(values: &[T], to: impl Fn(T) -> [u8; 8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(8 * values.len());
    for &v in values {
        out.extend_from_slice(&to(v));
    }
    out
}

/// `data` as VTK's compressed binary: the base64 of the header
/// `[blocks, block size, last partial size, compressed size of each]`
/// (`UInt64`) followed by the base64 of the compressed blocks.
fn compressed(data: &[u8], level: Level) -> Result<String, VtuError> {
    let blocks: Vec<&[u8]> = data.chunks(BLOCK).collect();
    // a small array on this thread; a large one's blocks in parallel
    let packed: Vec<Vec<u8>> = if blocks.len() < 4 {
        blocks
            .iter()
            .map(|b| deflate(b, level))
            .collect::<Result<_, _>>()?
    } else {
        blocks
            .par_iter()
            .map(|b| deflate(b, level))
            .collect::<Result<_, _>>()?
    };
    let mut header: Vec<u64> = vec![
        blocks.len() as u64,
        BLOCK as u64,
        (data.len() % BLOCK) as u64,
    ];
    header.extend(packed.iter().map(|b| b.len() as u64));
    let mut s = STANDARD.encode(le_bytes(&header, u64::to_le_bytes));
    STANDARD.encode_string(packed.concat(), &mut s);
    Ok(s)
}

thread_local! {
    /// This thread's zlib stream and its level, reset for every block:
    /// setting one up zeroes a few hundred KiB, which is what made vtkio's
    /// writer slow. A block at another level replaces it.
    static ZLIB: std::cell::RefCell<Option<(Level, flate2::Compress)>> =
        const { std::cell::RefCell::new(None) };
}

/// One block as a complete zlib stream at `level` (what a fresh encoder
/// writes).
fn deflate(block: &[u8], level: Level) -> Result<Vec<u8>, VtuError> {
    ZLIB.with(|z| {
        let mut z = z.borrow_mut();
        let stream = match &mut *z {
            Some((l, stream)) if *l == level => stream,
            slot => {
                let fresh = flate2::Compress::new(flate2::Compression::new(level.get()), true);
                &mut slot.insert((level, fresh)).1
            }
        };
        deflate_with(stream, block)
    })
}

/// [`deflate`] with the encoder `z` (at any level).
fn deflate_with(z: &mut flate2::Compress, block: &[u8]) -> Result<Vec<u8>, VtuError> {
    z.reset();
    // room for a block that does not compress; a level with fixed
    // Huffman codes can expand such a block by up to 1/8, and then the
    // stream goes on into more room
    let mut out = Vec::with_capacity(block.len() + block.len() / 1000 + 64);
    let start = z.total_in();
    loop {
        let read = (z.total_in() - start) as usize;
        let room = out.capacity() - out.len();
        match z.compress_vec(&block[read..], &mut out, flate2::FlushCompress::Finish) {
            Ok(flate2::Status::StreamEnd) => return Ok(out),
            Ok(_) if out.capacity() - out.len() < room || room == 0 => {
                out.reserve(block.len() / 8 + 64)
            }
            Ok(s) => return Err(VtuError::Compress(format!("block not finished: {s:?}"))),
            Err(e) => return Err(VtuError::Compress(e.to_string())),
        }
    }
}

/// One `<DataArray>` element.
fn array(
    out: &mut String,
    indent: &str,
    kind: &str,
    name: &str,
    components: usize,
    bytes: &[u8],
    level: Level,
) -> Result<(), VtuError> {
    let comps = if components > 1 {
        format!(" NumberOfComponents=\"{components}\"")
    } else {
        String::new()
    };
    out.push_str(&format!(
        "{indent}<DataArray type=\"{kind}\" Name=\"{name}\"{comps} format=\"binary\">"
    ));
    out.push_str(&compressed(bytes, level)?);
    out.push_str("</DataArray>\n");
    Ok(())
}

fn f64_bytes(buf: &IOBuffer) -> Result<Vec<u8>, VtuError> {
    match buf {
        IOBuffer::F64(v) => Ok(le_bytes(v, f64::to_le_bytes)),
        _ => Err(VtuError::Unsupported("a data array that is not f64")),
    }
}

/// The VTK cell type numbers.
fn cell_code(t: CellType) -> u8 {
    t as u8
}

/// Serialises a frame model (as [`crate::output::frame_model`] builds it)
/// as a zlib-compressed VTK XML `.vtu`.
pub fn write(vtk: &Vtk) -> Result<Vec<u8>, VtuError> {
    FrameWriter::default().write(vtk)
}

/// The components of a point array of kind `elem`.
fn components(elem: &ElementType) -> Result<usize, VtuError> {
    Ok(match elem {
        ElementType::Scalars { num_comp, .. } => *num_comp as usize,
        ElementType::Vectors => 3,
        ElementType::Tensors => 9,
        ElementType::Generic(c) => *c as usize,
        _ => return Err(VtuError::Unsupported("an attribute kind")),
    })
}

/// The `.pvtu` of a frame in pieces: the point arrays of `vtk` (one
/// piece's model, as [`crate::output::piece_model`] builds it; every piece
/// has the same arrays), each piece's file in `sources` (relative to the
/// `.pvtu`), and no ghost levels (a cell is in one piece only; points on a
/// cut are in each piece that has a cell there, with the same values).
/// ParaView and VTK read it with `vtkXMLPUnstructuredGridReader`.
pub fn pvtu(vtk: &Vtk, sources: &[String]) -> Result<String, VtuError> {
    let DataSet::UnstructuredGrid { pieces, .. } = &vtk.data else {
        return Err(VtuError::Unsupported("not an unstructured grid"));
    };
    let [vtkio::model::Piece::Inline(piece)] = pieces.as_slice() else {
        return Err(VtuError::Unsupported("not one inline piece"));
    };
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"PUnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n  <PUnstructuredGrid GhostLevel=\"0\">\n    <PPointData>\n",
    );
    for a in &piece.data.point {
        let Attribute::DataArray(d) = a else {
            return Err(VtuError::Unsupported("a field attribute"));
        };
        let components = components(&d.elem)?;
        let comps = if components > 1 {
            format!(" NumberOfComponents=\"{components}\"")
        } else {
            String::new()
        };
        s.push_str(&format!(
            "      <PDataArray type=\"Float64\" Name=\"{}\"{comps}/>\n",
            d.name
        ));
    }
    s.push_str("    </PPointData>\n    <PPoints>\n      <PDataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\"/>\n    </PPoints>\n");
    for f in sources {
        s.push_str(&format!("    <Piece Source=\"{f}\"/>\n"));
    }
    s.push_str("  </PUnstructuredGrid>\n</VTKFile>\n");
    Ok(s)
}

/// The writer of one run's frames. The points and the cells are the
/// reference configuration and the lattice's cells, the same in every
/// frame of a Lagrangian run, and a third of a frame's bytes (in 3D the
/// hexahedra's connectivity alone is 64 B per particle): their encoded
/// `<Points>` and `<Cells>` are kept and written again while the bytes
/// they come from are the same (same length and CRC-32), so that each
/// frame after the first deflates only its point fields. The output is
/// byte for byte that of [`write()`].
#[derive(Clone, Debug, Default)]
pub struct FrameWriter {
    /// (length, CRC-32) of the raw points and cells, and their XML.
    geometry: Option<(usize, u32, String)>,
    /// The zlib level of every array.
    level: Level,
}

impl FrameWriter {
    /// A writer at the zlib level `level` ([`FrameWriter::default`] is at
    /// [`Level::DEFAULT`], the bytes of [`write()`]).
    pub fn new(level: Level) -> Self {
        Self {
            geometry: None,
            level,
        }
    }

    /// Serialises `vtk` as [`write()`] does (at this writer's level),
    /// reusing the encoded points and cells of the previous frame when
    /// they are unchanged.
    pub fn write(&mut self, vtk: &Vtk) -> Result<Vec<u8>, VtuError> {
        write_with(vtk, &mut self.geometry, self.level)
    }
}

/// The `<Points>` and `<Cells>` elements of raw points, connectivity,
/// offsets and types.
fn geometry_xml(
    points: &[u8],
    conn: &[u8],
    offsets: &[u8],
    types: &[u8],
    level: Level,
) -> Result<String, VtuError> {
    let mut s = String::from("      <Points>\n");
    array(&mut s, "        ", "Float64", "Points", 3, points, level)?;
    s.push_str("      </Points>\n      <Cells>\n");
    array(&mut s, "        ", "UInt64", "connectivity", 1, conn, level)?;
    array(&mut s, "        ", "UInt64", "offsets", 1, offsets, level)?;
    array(&mut s, "        ", "UInt8", "types", 1, types, level)?;
    s.push_str("      </Cells>\n");
    Ok(s)
}

fn write_with(
    vtk: &Vtk,
    cache: &mut Option<(usize, u32, String)>,
    level: Level,
) -> Result<Vec<u8>, VtuError> {
    let DataSet::UnstructuredGrid { pieces, .. } = &vtk.data else {
        return Err(VtuError::Unsupported("not an unstructured grid"));
    };
    let [vtkio::model::Piece::Inline(piece)] = pieces.as_slice() else {
        return Err(VtuError::Unsupported("not one inline piece"));
    };
    let n = piece.points.len() / 3;
    let VertexNumbers::XML {
        connectivity,
        offsets,
    } = &piece.cells.cell_verts
    else {
        return Err(VtuError::Unsupported("legacy cell numbering"));
    };
    let m = piece.cells.types.len();
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\">\n  <UnstructuredGrid>\n",
    );
    s.push_str(&format!(
        "    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{m}\">\n      <PointData>\n"
    ));
    for a in &piece.data.point {
        let Attribute::DataArray(d) = a else {
            return Err(VtuError::Unsupported("a field attribute"));
        };
        let components = components(&d.elem)?;
        array(
            &mut s,
            "        ",
            "Float64",
            &d.name,
            components,
            &f64_bytes(&d.data)?,
            level,
        )?;
    }
    s.push_str("      </PointData>\n");
    let u64s = |v: &[u64]| le_bytes(v, u64::to_le_bytes);
    let raw = [
        f64_bytes(&piece.points)?,
        u64s(connectivity),
        u64s(offsets),
        piece.cells.types.iter().map(|&t| cell_code(t)).collect(),
    ];
    let len = raw.iter().map(Vec::len).sum::<usize>();
    let mut crc = crc32fast::Hasher::new();
    for r in &raw {
        // the length of each part too, so that bytes moved between the
        // parts do not read as the same geometry
        crc.update(&(r.len() as u64).to_le_bytes());
        crc.update(r);
    }
    let crc = crc.finalize();
    match cache {
        Some((l, c, xml)) if *l == len && *c == crc => s.push_str(xml),
        _ => {
            let xml = geometry_xml(&raw[0], &raw[1], &raw[2], &raw[3], level)?;
            s.push_str(&xml);
            *cache = Some((len, crc, xml));
        }
    }
    s.push_str("    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n");
    Ok(s.into_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    /// Decodes one compressed binary array back to its bytes.
    fn decode(text: &str, header_blocks: usize) -> Vec<u8> {
        // the header is 3 + blocks u64, base64 on its own
        let header_len = 8 * (3 + header_blocks);
        let header_b64 = header_len.div_ceil(3) * 4;
        let header = STANDARD.decode(&text[..header_b64]).expect("header");
        let size = |k: usize| u64::from_le_bytes(header[8 * k..8 * k + 8].try_into().unwrap());
        let blocks = STANDARD.decode(&text[header_b64..]).expect("blocks");
        let mut out = Vec::new();
        let mut at = 0;
        for b in 0..size(0) as usize {
            let len = size(3 + b) as usize;
            flate2::read::ZlibDecoder::new(&blocks[at..at + len])
                .read_to_end(&mut out)
                .expect("zlib");
            at += len;
        }
        out
    }

    /// A two-line model with one point field.
    fn model(points: Vec<f64>, conn: Vec<u64>, field: Vec<f64>) -> Vtk {
        use crate::output::{scalar_array, unstructured_grid};
        let cells = (conn, vec![2, 4], vec![CellType::Line, CellType::Line]);
        unstructured_grid("t", points, cells, vec![scalar_array("f", field)])
    }

    /// A run's writer gives every frame the bytes of a fresh one, reusing
    /// its points and cells only while they are the same: new fields, then
    /// moved points, then other cells, then the first geometry again.
    #[test]
    fn a_frame_writer_writes_the_bytes_of_a_fresh_one_frame_after_frame() {
        let p0: Vec<f64> = (0..9).map(f64::from).collect();
        let mut p1 = p0.clone();
        p1[4] += 0.5;
        let frames = [
            model(p0.clone(), vec![0, 1, 1, 2], vec![1.0, 2.0, 3.0]),
            model(p0.clone(), vec![0, 1, 1, 2], vec![4.0, 5.0, 6.0]),
            model(p1, vec![0, 1, 1, 2], vec![4.0, 5.0, 6.0]),
            model(p0.clone(), vec![0, 2, 2, 1], vec![4.0, 5.0, 6.0]),
            model(p0, vec![0, 1, 1, 2], vec![7.0, 8.0, 9.0]),
        ];
        let mut w = FrameWriter::default();
        let mut seen = Vec::new();
        for f in &frames {
            let fresh = write(f).expect("fresh");
            assert_eq!(w.write(f).expect("reused"), fresh);
            seen.push(fresh);
        }
        // the frames differ where their models do
        assert!(seen.windows(2).all(|p| p[0] != p[1]));
    }

    #[test]
    fn arrays_of_several_blocks_decode_to_their_bytes() {
        let data: Vec<u8> = (0..3 * BLOCK + 123).map(|i| (i * 7 % 251) as u8).collect();
        let text = compressed(&data, Level::DEFAULT).expect("compress");
        assert_eq!(decode(&text, 4), data);
        let exact: Vec<u8> = vec![5; 2 * BLOCK];
        assert_eq!(
            decode(&compressed(&exact, Level::DEFAULT).expect("compress"), 2),
            exact
        );
    }

    #[test]
    fn blocks_that_do_not_compress_are_written_whole_at_every_level() {
        // pseudo-random bytes (a 64-bit LCG's high bytes): level 1's fixed
        // codes expand them beyond the first guess of the output's size,
        // which failed a frame with "block not finished" before the
        // encoder was given more room
        let mut x = 0x2545_f491_4f6c_dd1d_u64;
        let data: Vec<u8> = (0..4 * BLOCK + 77)
            .map(|_| {
                x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                (x >> 56) as u8
            })
            .collect();
        assert_eq!(
            decode(&compressed(&data, Level::DEFAULT).expect("compress"), 5),
            data
        );
        for level in [0, 1, 6, 9] {
            let mut z = flate2::Compress::new(flate2::Compression::new(level), true);
            for block in data.chunks(BLOCK) {
                let packed = deflate_with(&mut z, block).expect("deflate");
                let mut back = Vec::new();
                flate2::read::ZlibDecoder::new(&packed[..])
                    .read_to_end(&mut back)
                    .expect("inflate");
                assert_eq!(back, block, "level {level}");
            }
        }
    }
}
