//! The mutations: one to four per case of a seed file — a bit flipped, a byte set to an
//! interesting value, a range deleted, duplicated elsewhere or inserted at random, the file
//! truncated, a run of digits replaced by an extreme number.

use geometry::rng::Rng;

const INTERESTING: [&[u8]; 14] = [
    b"0",
    b"-1",
    b"4294967296",
    b"18446744073709551616",
    b"1e400",
    b"-1e400",
    b"nan",
    b"inf",
    b"",
    b"\n",
    b" ",
    b"\"",
    b"{",
    b"\x00",
];

/// One to four mutations of `seed`.
pub fn mutate(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut v = seed.to_vec();
    for _ in 0..1 + rng.below(4) {
        let n = v.len();
        let at = rng.below(n + 1);
        match rng.below(8) {
            0 if n > 0 => v[at.min(n - 1)] ^= 1 << rng.below(8),
            1 if n > 0 => v[at.min(n - 1)] = [0u8, 0xff, 0x7f, 0x80, b'-', b'9', b'.', b'e'][rng.below(8)],
            2 => {
                let len = rng.below(64.min(n - at + 1));
                v.drain(at..at + len);
            }
            3 => {
                let len = rng.below(256.min(n - at + 1));
                let chunk = v[at..at + len].to_vec();
                let to = rng.below(v.len() + 1);
                v.splice(to..to, chunk);
            }
            4 => {
                let bytes: Vec<u8> = (0..1 + rng.below(8)).map(|_| rng.next_u64() as u8).collect();
                v.splice(at..at, bytes);
            }
            5 => v.truncate(at),
            _ => {
                // Replace a run of digits by an extreme value.
                let digits: Vec<usize> = (0..n).filter(|&i| v[i].is_ascii_digit()).collect();
                if !digits.is_empty() {
                    let s = digits[rng.below(digits.len())];
                    let e = (s..n).find(|&i| !v[i].is_ascii_digit()).unwrap_or(n);
                    v.splice(s..e, INTERESTING[rng.below(INTERESTING.len())].iter().copied());
                }
            }
        }
    }
    v
}
