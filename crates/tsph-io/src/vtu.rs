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
use std::io::Write;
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
    /// The file could not be written.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// An array's bytes as the file stores them (little-endian), read a
/// block at a time from the values they come from: a frame's arrays are
/// encoded without a byte copy of any of them (before, each array's bytes,
/// its compressed blocks concatenated and the whole frame's text were
/// copies in memory at once: 530 B per point of heap beside a 2D frame's
/// model, `examples/frame_memory.rs`).
#[derive(Clone, Copy)]
enum Raw<'a> {
    F64(&'a [f64]),
    U64(&'a [u64]),
    U8(&'a [u8]),
}

impl Raw<'_> {
    /// The number of bytes.
    fn len(self) -> usize {
        match self {
            Raw::F64(v) => 8 * v.len(),
            Raw::U64(v) => 8 * v.len(),
            Raw::U8(v) => v.len(),
        }
    }

    /// The bytes `[k BLOCK, (k + 1) BLOCK)` (fewer in the last block) into
    /// `buf`, replacing what it held. A block holds whole values
    /// (`BLOCK` is a multiple of 8).
    fn block(self, k: usize, buf: &mut Vec<u8>) {
        buf.clear();
        let values = |len: usize| k * BLOCK / 8..((k + 1) * BLOCK / 8).min(len);
        match self {
            Raw::F64(v) => v[values(v.len())]
                .iter()
                .for_each(|x| buf.extend_from_slice(&x.to_le_bytes())),
            Raw::U64(v) => v[values(v.len())]
                .iter()
                .for_each(|x| buf.extend_from_slice(&x.to_le_bytes())),
            Raw::U8(v) => buf.extend_from_slice(&v[k * BLOCK..((k + 1) * BLOCK).min(v.len())]),
        }
    }

    /// The number of blocks.
    fn blocks(self) -> usize {
        self.len().div_ceil(BLOCK)
    }

    /// Feeds the length (as a `u64`) and the bytes to `crc`.
    fn hash(self, crc: &mut crc32fast::Hasher) {
        crc.update(&(self.len() as u64).to_le_bytes());
        let mut buf = Vec::with_capacity(BLOCK);
        for k in 0..self.blocks() {
            self.block(k, &mut buf);
            crc.update(&buf);
        }
    }
}

const _: () = assert!(BLOCK.is_multiple_of(8), "a block holds whole 8-byte values");

/// `raw` as VTK's compressed binary, written to `out`: the base64 of the
/// header `[blocks, block size, last partial size, compressed size of
/// each]` (`UInt64`) followed by the base64 of the compressed blocks. The
/// blocks are deflated first (in parallel for a large array: the header
/// needs their sizes), then streamed through the base64 encoder, so the
/// array's compressed bytes are the only copy in memory.
fn compressed(out: &mut dyn Write, raw: Raw<'_>, level: Level) -> Result<(), VtuError> {
    let n = raw.blocks();
    let pack = |k: usize| {
        BLOCK_BYTES.with(|buf| {
            let mut buf = buf.borrow_mut();
            raw.block(k, &mut buf);
            deflate(&buf, level)
        })
    };
    // a small array on this thread; a large one's blocks in parallel
    let packed: Vec<Vec<u8>> = if n < 4 {
        (0..n).map(pack).collect::<Result<_, _>>()?
    } else {
        (0..n).into_par_iter().map(pack).collect::<Result<_, _>>()?
    };
    let mut header: Vec<u8> = Vec::with_capacity(8 * (3 + n));
    let sizes = [n, BLOCK, raw.len() % BLOCK]
        .into_iter()
        .chain(packed.iter().map(Vec::len));
    sizes.for_each(|x| header.extend_from_slice(&(x as u64).to_le_bytes()));
    out.write_all(STANDARD.encode(&header).as_bytes())?;
    let mut b64 = base64::write::EncoderWriter::new(&mut *out, &STANDARD);
    for p in &packed {
        b64.write_all(p)?;
    }
    b64.finish()?;
    Ok(())
}

/// [`compressed`] into a string (the tests' decoder reads it).
#[cfg(test)]
fn compressed_string(data: &[u8], level: Level) -> Result<String, VtuError> {
    let mut out = Vec::new();
    compressed(&mut out, Raw::U8(data), level)?;
    Ok(String::from_utf8(out).expect("base64 is ASCII"))
}

thread_local! {
    /// This thread's buffer of one block's bytes ([`Raw::block`]).
    static BLOCK_BYTES: std::cell::RefCell<Vec<u8>> =
        const { std::cell::RefCell::new(Vec::new()) };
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

/// One `<DataArray>` element, written to `out`.
fn array(
    out: &mut dyn Write,
    indent: &str,
    kind: &str,
    name: &str,
    components: usize,
    raw: Raw<'_>,
    level: Level,
) -> Result<(), VtuError> {
    let comps = if components > 1 {
        format!(" NumberOfComponents=\"{components}\"")
    } else {
        String::new()
    };
    write!(
        out,
        "{indent}<DataArray type=\"{kind}\" Name=\"{name}\"{comps} format=\"binary\">"
    )?;
    compressed(out, raw, level)?;
    out.write_all(b"</DataArray>\n")?;
    Ok(())
}

/// The values of an `f64` buffer.
fn f64s(buf: &IOBuffer) -> Result<&[f64], VtuError> {
    match buf {
        IOBuffer::F64(v) => Ok(v),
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
    geometry: Option<(usize, u32, Vec<u8>)>,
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
        let mut out = Vec::new();
        self.write_to(vtk, &mut out)?;
        Ok(out)
    }

    /// [`FrameWriter::write`] into `out`, an array at a time: beside the
    /// model, the heap holds one array's compressed blocks, not the
    /// frame's text.
    pub fn write_to(&mut self, vtk: &Vtk, out: &mut dyn Write) -> Result<(), VtuError> {
        write_with(vtk, &mut self.geometry, self.level, out)
    }

    /// [`FrameWriter::write_to`] a file `path`, atomically and forced to
    /// the disk ([`crate::output::write_atomic`]): a failed or killed
    /// write leaves the file that was there, or none, never a cut one.
    pub fn write_file(&mut self, vtk: &Vtk, path: &std::path::Path) -> std::io::Result<()> {
        crate::output::write_atomic_with(path, |file| {
            let mut out = std::io::BufWriter::with_capacity(1 << 20, file);
            match self.write_to(vtk, &mut out) {
                Ok(()) => out.flush(),
                Err(VtuError::Io(e)) => Err(e),
                Err(e) => Err(std::io::Error::other(e)),
            }
        })
    }
}

/// The `<Points>` and `<Cells>` elements of raw points, connectivity,
/// offsets and types.
fn geometry_xml(geometry: [Raw<'_>; 4], level: Level) -> Result<Vec<u8>, VtuError> {
    let [points, conn, offsets, types] = geometry;
    let mut s = b"      <Points>\n".to_vec();
    array(&mut s, "        ", "Float64", "Points", 3, points, level)?;
    s.extend_from_slice(b"      </Points>\n      <Cells>\n");
    array(&mut s, "        ", "UInt64", "connectivity", 1, conn, level)?;
    array(&mut s, "        ", "UInt64", "offsets", 1, offsets, level)?;
    array(&mut s, "        ", "UInt8", "types", 1, types, level)?;
    s.extend_from_slice(b"      </Cells>\n");
    Ok(s)
}

fn write_with(
    vtk: &Vtk,
    cache: &mut Option<(usize, u32, Vec<u8>)>,
    level: Level,
    out: &mut dyn Write,
) -> Result<(), VtuError> {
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
    out.write_all(
        b"<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\">\n  <UnstructuredGrid>\n",
    )?;
    write!(
        out,
        "    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{m}\">\n      <PointData>\n"
    )?;
    for a in &piece.data.point {
        let Attribute::DataArray(d) = a else {
            return Err(VtuError::Unsupported("a field attribute"));
        };
        let components = components(&d.elem)?;
        let values = Raw::F64(f64s(&d.data)?);
        array(
            out, "        ", "Float64", &d.name, components, values, level,
        )?;
    }
    out.write_all(b"      </PointData>\n")?;
    let types: Vec<u8> = piece.cells.types.iter().map(|&t| cell_code(t)).collect();
    let geometry = [
        Raw::F64(f64s(&piece.points)?),
        Raw::U64(connectivity),
        Raw::U64(offsets),
        Raw::U8(&types),
    ];
    let len = geometry.iter().map(|r| r.len()).sum::<usize>();
    let mut crc = crc32fast::Hasher::new();
    // the length of each part too, so that bytes moved between the parts
    // do not read as the same geometry
    geometry.iter().for_each(|r| r.hash(&mut crc));
    let crc = crc.finalize();
    match cache {
        Some((l, c, xml)) if *l == len && *c == crc => out.write_all(xml)?,
        _ => {
            let xml = geometry_xml(geometry, level)?;
            out.write_all(&xml)?;
            *cache = Some((len, crc, xml));
        }
    }
    out.write_all(b"    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n")?;
    Ok(())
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
        let text = compressed_string(&data, Level::DEFAULT).expect("compress");
        assert_eq!(decode(&text, 4), data);
        let exact: Vec<u8> = vec![5; 2 * BLOCK];
        assert_eq!(
            decode(
                &compressed_string(&exact, Level::DEFAULT).expect("compress"),
                2
            ),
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
            decode(
                &compressed_string(&data, Level::DEFAULT).expect("compress"),
                5
            ),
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
