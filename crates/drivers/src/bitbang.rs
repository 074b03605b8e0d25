//! Bidirectional DShot600 bit-banged on one GPIO port, as Betaflight does it on the STM32F4
//! (`drivers/dshot_bitbang.c`, `dshot_bitbang_decode.c`): a timer paces a DMA stream that
//! writes the port's set/reset register (BSRR) for the frame, then reads its input register
//! (IDR) for the reply. The four motors of the Matek F405-STD share GPIOC (PC6-PC9), so one
//! stream carries all four frames at once and one buffer holds all four replies.
//!
//! This module is the arithmetic of it, pure and host-tested; the board programs the timer and
//! the DMA stream (`boards/stm32f405/src/dshot.rs`).
//!
//! **The frame.** Each bit is [`SLOTS_PER_BIT`] timer periods. Bidirectional DShot is inverted:
//! the line idles high and a bit is a low pulse, one slot long for a 0 (0.56 us of 1.67) and
//! two for a 1 (1.11 us), against DShot600's 0.58 and 1.17 us. Slot 0 of every bit drives the
//! four pins low, slot 1 returns the pins whose bit is 0 high, slot 2 the others; a last word
//! leaves all four idle high. [`frame_words`] fills the [`FRAME_WORDS`] BSRR words.
//!
//! **The reply.** The port is sampled at three times the reply's bit rate (5/4 of the frame's,
//! 750 kbit/s: 2.25 MHz). [`reply_bits`] finds the start bit (the first low sample), then turns
//! every run of `n` equal samples into `max((n + 1) / 3, 1)` bits of that level, as Betaflight's
//! `decode_bb` does, until 21 bits are read; the last run, which the ESC ends by releasing the
//! line to its idle high, is as long as the 21 bits leave. What it returns is the 21 line levels
//! [`crate::dshot::decode_reply`] takes.

/// Timer periods per frame bit.
pub const SLOTS_PER_BIT: usize = 3;
/// BSRR words of one frame: 16 bits of [`SLOTS_PER_BIT`] slots, and the idle word after them.
pub const FRAME_WORDS: usize = 16 * SLOTS_PER_BIT + 1;
/// Samples per reply bit.
pub const OVERSAMPLING: usize = 3;
/// Bits of a reply on the line: the start bit and 20 bits of GCR.
pub const REPLY_BITS: u32 = 21;
/// The fewest samples after the start bit that can hold a reply (21 bits less two, at three
/// samples each): Betaflight's `MIN_VALID_BBSAMPLES`.
pub const MIN_REPLY_SAMPLES: usize = (21 - 2) * OVERSAMPLING;
/// The most samples a reply spans (21 bits and two, at three samples each):
/// Betaflight's `MAX_VALID_BBSAMPLES`.
pub const MAX_REPLY_SAMPLES: usize = (21 + 2) * OVERSAMPLING;
/// The fewest bits a reply's edges must account for before the last run is inferred.
const MIN_EDGE_BITS: u32 = 18;

/// The BSRR words that send `frames[i]` on pin `pins[i]` of the port (0..=15), all four at
/// once, inverted as bidirectional DShot is. A pin above 15 is left out (its bits would fall
/// outside the register's halves).
pub fn frame_words(frames: &[u16; 4], pins: &[u8; 4], out: &mut [u32; FRAME_WORDS]) {
    let mut all = 0u32;
    for &p in pins.iter().filter(|&&p| p < 16) {
        all |= 1 << p;
    }
    for bit in 0..16 {
        let mut zeros = 0u32;
        for (&f, &p) in frames.iter().zip(pins).filter(|(_, &p)| p < 16) {
            if f >> (15 - bit) & 1 == 0 {
                zeros |= 1 << p;
            }
        }
        let at = bit * SLOTS_PER_BIT;
        // BSRR: the low half sets a pin (high), the high half resets it (low).
        out[at] = all << 16;
        out[at + 1] = zeros;
        out[at + 2] = all & !zeros;
    }
    out[FRAME_WORDS - 1] = all;
}

/// The 21 line levels of the reply on pin `pin` (0..=15) in `samples` (the port's input
/// register, sampled [`OVERSAMPLING`] times a reply bit), the start bit the highest: `None`
/// when the line holds no reply (no start bit with room for a reply after it, too few edges, or
/// more bits than a reply has).
pub fn reply_bits(samples: &[u16], pin: u8) -> Option<u32> {
    if pin > 15 || samples.len() < MIN_REPLY_SAMPLES {
        return None;
    }
    let mask = 1u16 << pin;
    let search = samples.len() - MIN_REPLY_SAMPLES;
    let start = samples[..search].iter().position(|&s| s & mask == 0)?;
    let end = samples.len().min(start + MAX_REPLY_SAMPLES);
    let (mut line, mut bits) = (0u32, 0u32);
    let (mut level, mut run_start) = (false, start);
    for (i, &s) in samples.iter().enumerate().take(end).skip(start + 1) {
        let high = s & mask != 0;
        if high == level {
            continue;
        }
        let len = ((i - run_start + 1) / OVERSAMPLING).max(1) as u32;
        bits += len;
        if bits > REPLY_BITS {
            return None;
        }
        line = line << len | if level { (1 << len) - 1 } else { 0 };
        (level, run_start) = (high, i);
    }
    if bits < MIN_EDGE_BITS {
        return None;
    }
    let rest = REPLY_BITS - bits;
    Some(line << rest | if level { (1 << rest) - 1 } else { 0 })
}

/// One pin's reply being read by [`replies`].
#[derive(Clone, Copy)]
struct Reading {
    /// The sample of the start bit, once found.
    start: Option<usize>,
    level: bool,
    run_start: usize,
    line: u32,
    bits: u32,
    /// Too many bits: no reply.
    over: bool,
}

impl Reading {
    const IDLE: Self = Self {
        start: None,
        level: false,
        run_start: 0,
        line: 0,
        bits: 0,
        over: false,
    };

    /// The run that ends at sample `i`, where the line turns to `high`.
    fn edge(&mut self, i: usize, high: bool) {
        let len = ((i - self.run_start + 1) / OVERSAMPLING).max(1) as u32;
        self.bits += len;
        self.over |= self.bits > REPLY_BITS;
        if !self.over {
            self.line = self.line << len | if self.level { (1 << len) - 1 } else { 0 };
        }
        (self.level, self.run_start) = (high, i);
    }

    fn finish(&self) -> Option<u32> {
        self.start?;
        if self.over || self.bits < MIN_EDGE_BITS {
            return None;
        }
        let rest = REPLY_BITS - self.bits;
        Some(self.line << rest | if self.level { (1 << rest) - 1 } else { 0 })
    }
}

/// The replies on the four `pins` in one pass over `samples`: for each pin what
/// [`reply_bits`] reads there, at one comparison a sample where no line moves (on the
/// Cortex-M4F, 5 503 instructions for 200 samples against 7 751 for four [`reply_bits`]).
pub fn replies(samples: &[u16], pins: &[u8; 4]) -> [Option<u32>; 4] {
    let mut r = [Reading::IDLE; 4];
    let Some(search) = samples.len().checked_sub(MIN_REPLY_SAMPLES) else {
        return [None; 4];
    };
    let masks = pins.map(|p| if p < 16 { 1u16 << p } else { 0 });
    let all = masks.iter().fold(0, |a, m| a | m);
    let mut prev = samples.first().map_or(0xFFFF, |&s| s);
    for (m, rd) in masks.iter().zip(r.iter_mut()) {
        if *m != 0 && prev & m == 0 && search > 0 {
            rd.start = Some(0);
        }
    }
    for (i, &s) in samples.iter().enumerate().skip(1) {
        let moved = (s ^ prev) & all;
        if moved == 0 {
            continue;
        }
        prev = s;
        for (m, rd) in masks.iter().zip(r.iter_mut()) {
            if moved & m == 0 {
                continue;
            }
            let high = s & m != 0;
            match rd.start {
                None if !high && i < search => {
                    (rd.start, rd.run_start) = (Some(i), i);
                }
                Some(start) if i < start + MAX_REPLY_SAMPLES => rd.edge(i, high),
                _ => {}
            }
        }
    }
    r.map(|rd| rd.finish())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dshot::{decode_reply, encode_reply, reply_word, Reply};
    use proptest::prelude::*;

    /// The four lines' levels, slot by slot, when the port applies `words` in turn from idle
    /// high.
    fn lines(words: &[u32], pins: &[u8; 4]) -> Vec<[bool; 4]> {
        let mut port = 0xFFFFu32;
        words
            .iter()
            .map(|w| {
                port = (port | (w & 0xFFFF)) & !(w >> 16);
                core::array::from_fn(|i| port >> pins[i] & 1 == 1)
            })
            .collect()
    }

    #[test]
    fn every_bit_is_a_low_pulse_of_one_slot_for_0_and_two_for_1() {
        let frames = [0x82C9, 0x0609, 0x000F, 0xFFE1];
        let pins = [6, 7, 8, 9];
        let mut out = [0; FRAME_WORDS];
        frame_words(&frames, &pins, &mut out);
        let l = lines(&out, &pins);
        for (m, &f) in frames.iter().enumerate() {
            for bit in 0..16 {
                let at = bit * SLOTS_PER_BIT;
                let low = (0..3).filter(|s| !l[at + s][m]).count();
                let want = if f >> (15 - bit) & 1 == 1 { 2 } else { 1 };
                assert_eq!(low, want, "motor {m} bit {bit} of {f:#06x}");
                assert!(!l[at][m], "each bit starts low");
            }
            assert!(l[FRAME_WORDS - 1][m], "the line is left idle high");
        }
        // No other pin of the port is touched.
        assert!(out.iter().all(|w| w & !(0x03C0 | 0x03C0 << 16) == 0));
    }

    #[test]
    fn a_pin_outside_the_port_is_left_out() {
        let mut out = [0; FRAME_WORDS];
        frame_words(&[0xFFFF; 4], &[6, 7, 8, 16], &mut out);
        assert!(out.iter().all(|w| w & !(0x01C0 | 0x01C0 << 16) == 0));
        assert_eq!(reply_bits(&[0; 100], 16), None);
    }

    /// The samples of a port whose pins answer `words` after `delays` samples of idle, sampled
    /// `per_bit` times a reply bit (3 nominal; an ESC's clock a few per cent off stretches it).
    fn sampled(words: &[u16; 4], pins: &[u8; 4], delays: &[f64; 4], per_bit: f64) -> Vec<u16> {
        let n = 200;
        (0..n)
            .map(|k| {
                let mut port = 0xFFFFu16;
                for m in 0..4 {
                    let t = (k as f64 + 0.5 - delays[m]) / per_bit;
                    if (0.0..21.0).contains(&t) {
                        let line = encode_reply(words[m]);
                        let level = line >> (20 - t as u32) & 1;
                        if level == 0 {
                            port &= !(1 << pins[m]);
                        }
                    }
                }
                port
            })
            .collect()
    }

    #[test]
    fn the_reply_vectors_decode_from_the_sampled_port() {
        let words = [0x3F47, 0x064D, 0xFFF0, reply_word(0x123)];
        let pins = [6, 7, 8, 9];
        let s = sampled(&words, &pins, &[40.0, 41.3, 62.7, 90.0], 3.0);
        let got: Vec<_> = (0..4)
            .map(|m| reply_bits(&s, pins[m]).map(decode_reply))
            .collect();
        assert_eq!(got[0], Some(Ok(Reply::PeriodUs(1000))));
        assert_eq!(got[1], Some(Ok(Reply::PeriodUs(100))));
        assert_eq!(got[2], Some(Ok(Reply::Stopped)));
        // 0x123: exponent 0, mantissa 0x123.
        assert_eq!(got[3], Some(Ok(Reply::PeriodUs(0x123))));
    }

    #[test]
    fn an_idle_line_or_a_short_buffer_holds_no_reply() {
        assert_eq!(reply_bits(&[0xFFFF; 200], 6), None);
        assert_eq!(reply_bits(&[0xFFFF; 10], 6), None);
        assert_eq!(reply_bits(&[], 6), None);
        // A line held low (a shorted or unpowered ESC) has no edges.
        assert_eq!(reply_bits(&[0; 200], 6), None);
    }

    proptest! {
        /// Every 12-bit value, at any phase of the sampling, and with the ESC's clock up to
        /// 8 % off the nominal bit rate, is read back exactly. Each run of `r` equal bits is
        /// measured on its own, as `n` samples with `D - 1 < n < D + 1` for its duration of
        /// `D = 3 r (1 + s)` samples, and `(n + 1) / 3` is `r` while `|s| <= 1 / (3 r)`: GCR
        /// has no run longer than 3 bits (no code holds more than two zeros in a row, none
        /// starts with two or ends with one followed by a code starting with two), so 11 %.
        #[test]
        fn every_value_round_trips_through_the_sampled_line(
            value in 0u16..0x1000,
            delay in 10.0f64..100.0,
            per_bit in 2.76f64..3.24,
        ) {
            let words = [reply_word(value); 4];
            let pins = [6, 7, 8, 9];
            let s = sampled(&words, &pins, &[delay; 4], per_bit);
            let raw = reply_bits(&s, 6);
            prop_assert_eq!(raw, Some(encode_reply(reply_word(value))));
        }

        /// Any port content: never a panic, and what is read is 21 bits.
        #[test]
        fn any_samples_give_21_bits_or_none(s in proptest::collection::vec(any::<u16>(), 0..300)) {
            if let Some(raw) = reply_bits(&s, 7) {
                prop_assert!(raw < 1 << 21);
            }
        }

        /// The one pass reads what four passes of `reply_bits` read, on replies (any values,
        /// delays and clocks, a pin left out) and on lines of random runs.
        #[test]
        fn one_pass_reads_what_each_pin_reads(
            values in proptest::array::uniform4(0u16..0x1000),
            delays in proptest::array::uniform4(0.0f64..130.0),
            per_bit in 2.5f64..3.5,
            noise in proptest::collection::vec((0usize..200, any::<u16>()), 0..6),
        ) {
            let pins = [6, 7, 8, 9];
            let mut s = sampled(&values.map(reply_word), &pins, &delays, per_bit);
            for (at, v) in noise {
                s[at] ^= v;
            }
            for cut in [s.len(), 120, 60, 0] {
                let want = pins.map(|p| reply_bits(&s[..cut], p));
                prop_assert_eq!(replies(&s[..cut], &pins), want);
            }
            let odd = [6, 7, 8, 16];
            prop_assert_eq!(replies(&s, &odd), odd.map(|p| reply_bits(&s, p)));
        }
    }
}
