//! The Go2's message checksum: CRC-32 with polynomial 0x04C11DB7, init 0xFFFFFFFF, MSB first, no
//! reflection, no final XOR (the CRC-32/MPEG-2 parameters), fed 32-bit words.

/// Byte-at-a-time table for the MSB-first CRC, built at compile time (1 KiB of flash). The bit-serial form
/// would cost about 6500 shift steps per `LowCmd_`, a noticeable share of a 1 kHz loop on a Cortex-M4.
const TABLE: [u32; 256] = {
    let mut table = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u32) << 24;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000_0000 != 0 {
                (crc << 1) ^ 0x04C1_1DB7
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// Continues a CRC-32/MPEG-2 over `bytes`, each byte fed MSB first. Start with `0xFFFF_FFFF`.
pub fn crc32_mpeg2(mut crc: u32, bytes: &[u8]) -> u32 {
    for &b in bytes {
        crc = (crc << 8) ^ TABLE[((crc >> 24) as u8 ^ b) as usize];
    }
    crc
}

/// The Go2 CRC of a C struct image: over its little-endian u32 words, all but the last (the `crc` field
/// itself), each word fed MSB first, i.e. its bytes in reverse order.
pub fn go2_crc(image: &[u8]) -> u32 {
    let words = (image.len() / 4).saturating_sub(1);
    image.chunks_exact(4).take(words).fold(0xFFFF_FFFF, |crc, word| {
        crc32_mpeg2(crc, &[word[3], word[2], word[1], word[0]])
    })
}
