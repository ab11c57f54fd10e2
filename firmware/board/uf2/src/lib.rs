//! ELF → UF2 for the RP2040's USB mass-storage bootloader.
//!
//! UF2 (Microsoft's USB Flashing Format) is a sequence of 512-byte blocks, each carrying 256
//! bytes for one flash address. The loadable bytes are the ELF's `PT_LOAD` segments at their
//! physical (load) addresses, which must all lie in the RP2040's flash window; segments with no
//! file bytes (`.bss`) are skipped. Bytes of a 256-byte page that no segment covers are zero.

use std::collections::BTreeMap;
use std::fmt;

/// The UF2 family id of the RP2040.
pub const RP2040_FAMILY_ID: u32 = 0xe48b_ff56;
/// Where the RP2040's XIP flash starts.
pub const FLASH_START: u32 = 0x1000_0000;
/// The end of the flash window (16 MiB, the most the RP2040 addresses).
pub const FLASH_END: u32 = 0x1100_0000;
/// Bytes of one UF2 block.
pub const BLOCK_BYTES: usize = 512;
/// Payload bytes per block (what the RP2040 bootloader accepts).
pub const PAYLOAD_BYTES: usize = 256;
/// First magic word.
pub const MAGIC_START0: u32 = 0x0A32_4655;
/// Second magic word.
pub const MAGIC_START1: u32 = 0x9E5D_5157;
/// Final magic word.
pub const MAGIC_END: u32 = 0x0AB1_6F30;
/// Flag: the family id field is present.
pub const FLAG_FAMILY_ID_PRESENT: u32 = 0x0000_2000;

const PT_LOAD: u32 = 1;

/// Why an ELF could not be converted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Error {
    /// Not an ELF file, or not a 32-bit little-endian one.
    NotElf32Le,
    /// A header or segment points outside the file.
    Truncated,
    /// A loadable segment lies (partly) outside the flash window.
    OutsideFlash {
        /// The segment's physical address.
        paddr: u32,
        /// Its size in the file.
        filesz: u32,
    },
    /// Two loadable segments share bytes.
    Overlap(u32),
    /// No loadable bytes at all.
    Empty,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::NotElf32Le => write!(f, "not a 32-bit little-endian ELF file"),
            Error::Truncated => write!(f, "the ELF file is truncated"),
            Error::OutsideFlash { paddr, filesz } => write!(
                f,
                "segment of {filesz} bytes at {paddr:#010x} is outside flash \
                 ({FLASH_START:#010x}..{FLASH_END:#010x})"
            ),
            Error::Overlap(addr) => write!(f, "segments overlap at {addr:#010x}"),
            Error::Empty => write!(f, "the ELF has no loadable bytes"),
        }
    }
}

impl std::error::Error for Error {}

/// One loadable segment: its physical address and file bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment<'a> {
    /// Load address.
    pub paddr: u32,
    /// The bytes the file holds for it.
    pub bytes: &'a [u8],
}

fn u16_at(b: &[u8], at: usize) -> Result<u16, Error> {
    let s = b.get(at..at + 2).ok_or(Error::Truncated)?;
    Ok(u16::from_le_bytes([s[0], s[1]]))
}

fn u32_at(b: &[u8], at: usize) -> Result<u32, Error> {
    let s = b.get(at..at + 4).ok_or(Error::Truncated)?;
    Ok(u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

/// The `PT_LOAD` segments of a 32-bit little-endian ELF that carry file bytes.
pub fn load_segments(elf: &[u8]) -> Result<Vec<Segment<'_>>, Error> {
    // e_ident: magic, class 1 (32-bit), data 1 (little-endian).
    if elf.len() < 52 || elf[..4] != [0x7f, b'E', b'L', b'F'] || elf[4] != 1 || elf[5] != 1 {
        return Err(Error::NotElf32Le);
    }
    let phoff = u32_at(elf, 0x1c)? as usize;
    let phentsize = u16_at(elf, 0x2a)? as usize;
    let phnum = u16_at(elf, 0x2c)? as usize;
    if phnum > 0 && phentsize < 32 {
        return Err(Error::Truncated);
    }
    let mut segments = Vec::new();
    for i in 0..phnum {
        let ph = phoff + i * phentsize;
        if u32_at(elf, ph)? != PT_LOAD {
            continue;
        }
        let offset = u32_at(elf, ph + 4)? as usize;
        let paddr = u32_at(elf, ph + 12)?;
        let filesz = u32_at(elf, ph + 16)?;
        if filesz == 0 {
            continue;
        }
        let end = u64::from(paddr) + u64::from(filesz);
        if paddr < FLASH_START || end > u64::from(FLASH_END) {
            return Err(Error::OutsideFlash { paddr, filesz });
        }
        let bytes = elf
            .get(offset..offset + filesz as usize)
            .ok_or(Error::Truncated)?;
        segments.push(Segment { paddr, bytes });
    }
    Ok(segments)
}

/// The UF2 image of `elf` for the given family.
pub fn elf_to_uf2(elf: &[u8], family_id: u32) -> Result<Vec<u8>, Error> {
    let mut pages: BTreeMap<u32, [u8; PAYLOAD_BYTES]> = BTreeMap::new();
    // Which bytes of each page are written, to catch overlapping segments.
    let mut written: BTreeMap<u32, [bool; PAYLOAD_BYTES]> = BTreeMap::new();
    for seg in load_segments(elf)? {
        for (i, &byte) in seg.bytes.iter().enumerate() {
            let addr = seg.paddr + i as u32;
            let page = addr & !(PAYLOAD_BYTES as u32 - 1);
            let at = (addr - page) as usize;
            let seen = written.entry(page).or_insert([false; PAYLOAD_BYTES]);
            if seen[at] {
                return Err(Error::Overlap(addr));
            }
            seen[at] = true;
            pages.entry(page).or_insert([0; PAYLOAD_BYTES])[at] = byte;
        }
    }
    if pages.is_empty() {
        return Err(Error::Empty);
    }
    let count = pages.len() as u32;
    let mut out = Vec::with_capacity(pages.len() * BLOCK_BYTES);
    for (number, (addr, payload)) in pages.iter().enumerate() {
        let header = [
            MAGIC_START0,
            MAGIC_START1,
            FLAG_FAMILY_ID_PRESENT,
            *addr,
            PAYLOAD_BYTES as u32,
            number as u32,
            count,
            family_id,
        ];
        for word in header {
            out.extend_from_slice(&word.to_le_bytes());
        }
        out.extend_from_slice(payload);
        // The data area is 476 bytes; the rest of it is padding.
        out.resize(out.len() + (476 - PAYLOAD_BYTES), 0);
        out.extend_from_slice(&MAGIC_END.to_le_bytes());
    }
    Ok(out)
}

/// One block read back from a UF2 image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Block {
    /// Flags word.
    pub flags: u32,
    /// Flash address of the payload.
    pub target_addr: u32,
    /// Block number, from 0.
    pub number: u32,
    /// Total blocks in the image.
    pub count: u32,
    /// Family id (with [`FLAG_FAMILY_ID_PRESENT`]).
    pub family_id: u32,
    /// The payload.
    pub payload: Vec<u8>,
}

/// Why a UF2 image is malformed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Uf2Error {
    /// The length is not a whole number of blocks, or zero.
    BadLength(usize),
    /// A block's magic words are wrong.
    BadMagic(usize),
    /// A block's payload size is over 476 bytes.
    BadPayloadSize(usize),
}

impl fmt::Display for Uf2Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Uf2Error::BadLength(n) => write!(f, "{n} bytes is not a whole number of UF2 blocks"),
            Uf2Error::BadMagic(i) => write!(f, "block {i}: bad magic"),
            Uf2Error::BadPayloadSize(i) => write!(f, "block {i}: bad payload size"),
        }
    }
}

impl std::error::Error for Uf2Error {}

/// Parses a UF2 image into its blocks, checking length, magic words and payload sizes.
pub fn parse_uf2(image: &[u8]) -> Result<Vec<Block>, Uf2Error> {
    if image.is_empty() || image.len() % BLOCK_BYTES != 0 {
        return Err(Uf2Error::BadLength(image.len()));
    }
    image
        .chunks_exact(BLOCK_BYTES)
        .enumerate()
        .map(|(i, b)| {
            let word = |at: usize| u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
            if word(0) != MAGIC_START0 || word(4) != MAGIC_START1 || word(508) != MAGIC_END {
                return Err(Uf2Error::BadMagic(i));
            }
            let size = word(16) as usize;
            if size > 476 {
                return Err(Uf2Error::BadPayloadSize(i));
            }
            Ok(Block {
                flags: word(8),
                target_addr: word(12),
                number: word(20),
                count: word(24),
                family_id: word(28),
                payload: b[32..32 + size].to_vec(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A minimal ELF32 LE file: a header, then program headers `(type, paddr, bytes, memsz)`,
    /// then the segments' bytes.
    fn elf(segments: &[(u32, u32, &[u8], u32)]) -> Vec<u8> {
        let phoff = 52u32;
        let mut data_at = phoff + 32 * segments.len() as u32;
        let mut out = vec![0u8; 52];
        out[..6].copy_from_slice(&[0x7f, b'E', b'L', b'F', 1, 1]);
        out[6] = 1; // EV_CURRENT
        out[16..18].copy_from_slice(&2u16.to_le_bytes()); // ET_EXEC
        out[18..20].copy_from_slice(&40u16.to_le_bytes()); // EM_ARM
        out[0x1c..0x20].copy_from_slice(&phoff.to_le_bytes());
        out[0x28..0x2a].copy_from_slice(&52u16.to_le_bytes());
        out[0x2a..0x2c].copy_from_slice(&32u16.to_le_bytes());
        out[0x2c..0x2e].copy_from_slice(&(segments.len() as u16).to_le_bytes());
        for &(p_type, paddr, bytes, memsz) in segments {
            // p_type, p_offset, p_vaddr (a RAM address, to show paddr is what counts), p_paddr,
            // p_filesz, p_memsz, p_flags, p_align.
            for word in [
                p_type,
                data_at,
                0x2000_0000,
                paddr,
                bytes.len() as u32,
                memsz,
                4,
                4,
            ] {
                out.extend_from_slice(&word.to_le_bytes());
            }
            data_at += bytes.len() as u32;
        }
        for &(_, _, bytes, _) in segments {
            out.extend_from_slice(bytes);
        }
        out
    }

    #[test]
    fn segments_become_256_byte_blocks_at_their_load_addresses() {
        let boot2: Vec<u8> = (0..=255).collect();
        let text: Vec<u8> = (0..300).map(|i| (i % 251) as u8).collect();
        let file = elf(&[
            // Out of address order, as cortex-m-rt's vector table comes before .boot2.
            (PT_LOAD, 0x1000_0100, &text, 300),
            (PT_LOAD, 0x1000_0000, &boot2, 256),
            (PT_LOAD, 0x2000_0000, &[], 64), // .bss: no file bytes
            (6, 0x1234, &[9; 4], 4),         // not PT_LOAD (PT_PHDR)
            (PT_LOAD, 0x1000_0400, b"tail", 4),
        ]);
        let image = elf_to_uf2(&file, RP2040_FAMILY_ID).expect("converts");
        let blocks = parse_uf2(&image).expect("parses");
        let addrs: Vec<u32> = blocks.iter().map(|b| b.target_addr).collect();
        assert_eq!(addrs, [0x1000_0000, 0x1000_0100, 0x1000_0200, 0x1000_0400]);
        for (i, b) in blocks.iter().enumerate() {
            assert_eq!(b.number, i as u32);
            assert_eq!(b.count, 4);
            assert_eq!(b.flags, FLAG_FAMILY_ID_PRESENT);
            assert_eq!(b.family_id, RP2040_FAMILY_ID);
            assert_eq!(b.payload.len(), PAYLOAD_BYTES);
        }
        assert_eq!(blocks[0].payload, boot2);
        assert_eq!(blocks[1].payload, text[..256]);
        assert_eq!(&blocks[2].payload[..44], &text[256..]);
        assert!(blocks[2].payload[44..].iter().all(|&b| b == 0));
        assert_eq!(&blocks[3].payload[..4], b"tail");
        // Padding between the payload and the final magic is zero.
        assert!(image[32 + 256..508].iter().all(|&b| b == 0));
    }

    #[test]
    fn a_segment_outside_flash_is_refused() {
        let file = elf(&[(PT_LOAD, 0x2000_0000, &[1, 2, 3], 3)]);
        assert_eq!(
            elf_to_uf2(&file, RP2040_FAMILY_ID),
            Err(Error::OutsideFlash {
                paddr: 0x2000_0000,
                filesz: 3
            })
        );
        let past_end = elf(&[(PT_LOAD, FLASH_END - 2, &[1, 2, 3], 3)]);
        assert!(matches!(
            elf_to_uf2(&past_end, RP2040_FAMILY_ID),
            Err(Error::OutsideFlash { .. })
        ));
    }

    #[test]
    fn overlapping_segments_are_refused() {
        let file = elf(&[
            (PT_LOAD, 0x1000_0000, &[1; 16], 16),
            (PT_LOAD, 0x1000_000f, &[2; 4], 4),
        ]);
        assert_eq!(
            elf_to_uf2(&file, RP2040_FAMILY_ID),
            Err(Error::Overlap(0x1000_000f))
        );
    }

    #[test]
    fn what_is_not_a_32_bit_little_endian_elf_is_refused() {
        assert_eq!(
            elf_to_uf2(b"not an elf", RP2040_FAMILY_ID),
            Err(Error::NotElf32Le)
        );
        let mut elf64 = elf(&[(PT_LOAD, 0x1000_0000, &[1], 1)]);
        elf64[4] = 2;
        assert_eq!(elf_to_uf2(&elf64, RP2040_FAMILY_ID), Err(Error::NotElf32Le));
        let mut truncated = elf(&[(PT_LOAD, 0x1000_0000, &[1; 8], 8)]);
        truncated.truncate(truncated.len() - 4);
        assert_eq!(
            elf_to_uf2(&truncated, RP2040_FAMILY_ID),
            Err(Error::Truncated)
        );
        assert_eq!(elf_to_uf2(&elf(&[]), RP2040_FAMILY_ID), Err(Error::Empty));
    }

    /// CRC-32/MPEG-2, the boot ROM's check of the second-stage bootloader.
    fn crc32_mpeg2(bytes: &[u8]) -> u32 {
        let mut crc = 0xffff_ffffu32;
        for &b in bytes {
            crc ^= u32::from(b) << 24;
            for _ in 0..8 {
                crc = if crc & 0x8000_0000 != 0 {
                    (crc << 1) ^ 0x04c1_1db7
                } else {
                    crc << 1
                };
            }
        }
        crc
    }

    /// On the real board ELF when `MBOT_BOARD_ELF` names it (`../build` does): the image starts
    /// with a boot2 whose CRC the boot ROM accepts, followed by a sane vector table.
    #[test]
    fn the_board_elf_converts_into_a_bootable_image() {
        let Some(path) = std::env::var_os("MBOT_BOARD_ELF") else {
            eprintln!("MBOT_BOARD_ELF not set: checked by ../build only");
            return;
        };
        let file = std::fs::read(&path).expect("MBOT_BOARD_ELF is readable");
        let blocks =
            parse_uf2(&elf_to_uf2(&file, RP2040_FAMILY_ID).expect("converts")).expect("parses");
        assert_eq!(blocks[0].target_addr, FLASH_START);
        assert!(blocks
            .windows(2)
            .all(|w| w[0].target_addr < w[1].target_addr));
        let boot2 = &blocks[0].payload;
        let stored = u32::from_le_bytes([boot2[252], boot2[253], boot2[254], boot2[255]]);
        assert_eq!(crc32_mpeg2(&boot2[..252]), stored, "boot2 CRC");
        let vectors = &blocks[1].payload;
        assert_eq!(blocks[1].target_addr, FLASH_START + 0x100);
        let word = |at: usize| {
            u32::from_le_bytes([
                vectors[at],
                vectors[at + 1],
                vectors[at + 2],
                vectors[at + 3],
            ])
        };
        let (stack, reset) = (word(0), word(4));
        assert!(
            (0x2000_0000..=0x2004_2000).contains(&stack),
            "initial SP {stack:#x}"
        );
        assert!(
            reset & 1 == 1 && (FLASH_START..FLASH_END).contains(&reset),
            "reset {reset:#x}"
        );
    }

    #[test]
    fn malformed_images_are_caught_by_the_parser() {
        let file = elf(&[(PT_LOAD, 0x1000_0000, &[7; 4], 4)]);
        let mut image = elf_to_uf2(&file, RP2040_FAMILY_ID).expect("converts");
        assert_eq!(parse_uf2(&image[..511]), Err(Uf2Error::BadLength(511)));
        image[508] ^= 1;
        assert_eq!(parse_uf2(&image), Err(Uf2Error::BadMagic(0)));
    }
}
