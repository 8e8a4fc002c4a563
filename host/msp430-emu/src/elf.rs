//! Loading the image `cargo xtask firmware` builds: its loadable segments
//! at their load (flash) addresses, and its symbols.

use std::collections::HashMap;
use std::path::Path;

use object::elf::PT_LOAD;
use object::read::elf::{ElfFile32, ProgramHeader};
use object::{Endianness, Object, ObjectSection, ObjectSymbol};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum ElfError {
    #[error("reading {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("not a 32-bit ELF: {0}")]
    Parse(#[from] object::Error),
    #[error("not an MSP430 ELF (e_machine {0})")]
    Machine(u16),
    #[error("segment at 0x{addr:x} (+{len} B) lies outside the 64 KB address space")]
    Range { addr: u64, len: u64 },
}

/// One contiguous piece of the image at its load address.
#[derive(Debug, Clone)]
pub struct Chunk {
    pub addr: u16,
    pub bytes: Vec<u8>,
}

/// A parsed image: what to program, and the symbol table.
#[derive(Debug, Clone)]
pub struct Image {
    pub chunks: Vec<Chunk>,
    pub symbols: HashMap<String, u16>,
    /// Size of each symbol that has one (functions, objects).
    pub sizes: HashMap<String, u16>,
}

/// `EM_MSP430`.
const EM_MSP430: u16 = 105;

impl Image {
    pub fn load(path: &Path) -> Result<Self, ElfError> {
        let data = std::fs::read(path).map_err(|source| ElfError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&data)
    }

    pub fn parse(data: &[u8]) -> Result<Self, ElfError> {
        let elf = ElfFile32::<Endianness>::parse(data)?;
        let endian = elf.endian();
        let machine = elf.elf_header().e_machine.get(endian).0;
        if machine != EM_MSP430 {
            return Err(ElfError::Machine(machine));
        }
        // Section file ranges: a PT_LOAD that holds none of them is the
        // ELF header's own segment (lld maps it at 0), not part of the image.
        let ranges: Vec<(u64, u64)> = elf
            .sections()
            .filter(|s| s.size() > 0)
            .filter_map(|s| s.file_range())
            .collect();
        let mut chunks = Vec::new();
        for ph in elf.elf_program_headers() {
            if ph.p_type(endian) != PT_LOAD || ph.p_filesz(endian) == 0 {
                continue;
            }
            let off = u64::from(ph.p_offset(endian));
            let len = u64::from(ph.p_filesz(endian));
            if !ranges.iter().any(|&(o, l)| o >= off && o + l <= off + len) {
                continue;
            }
            let addr = u64::from(ph.p_paddr(endian));
            if addr + len > 0x1_0000 {
                return Err(ElfError::Range { addr, len });
            }
            let bytes = ph
                .data(endian, data)
                .map_err(|_| ElfError::Range { addr, len })?
                .to_vec();
            chunks.push(Chunk {
                addr: addr as u16,
                bytes,
            });
        }
        let mut symbols = HashMap::new();
        let mut sizes = HashMap::new();
        for sym in elf.symbols() {
            let Ok(name) = sym.name() else { continue };
            if name.is_empty() || sym.address() > 0xFFFF {
                continue;
            }
            symbols.insert(name.to_string(), sym.address() as u16);
            if sym.size() > 0 && sym.size() <= 0xFFFF {
                sizes.insert(name.to_string(), sym.size() as u16);
            }
        }
        Ok(Image {
            chunks,
            symbols,
            sizes,
        })
    }

    /// The bytes the image programs at `addr..addr + len`, if it does.
    pub fn bytes_at(&self, addr: u16, len: usize) -> Option<&[u8]> {
        self.chunks.iter().find_map(|c| {
            let off = usize::from(addr.checked_sub(c.addr)?);
            c.bytes.get(off..off + len)
        })
    }

    /// `SLEDGE_BUILD_ID`, the build id the sledge image reports in `Hello`.
    pub fn build_id(&self) -> Option<u32> {
        let b = self.bytes_at(self.symbol("SLEDGE_BUILD_ID")?, 4)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    pub fn symbol(&self, name: &str) -> Option<u16> {
        self.symbols.get(name).copied()
    }

    /// The function whose body holds `addr`, for reports.
    pub fn function_at(&self, addr: u16) -> Option<&str> {
        self.symbols
            .iter()
            .filter(|(n, &a)| {
                a <= addr
                    && self
                        .sizes
                        .get(*n)
                        .is_some_and(|&s| addr < a.saturating_add(s))
            })
            .map(|(n, _)| n.as_str())
            .next()
    }
}
