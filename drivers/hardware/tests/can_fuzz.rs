//! Random-input tests of the CAN text parsers (slcan, socketcand, candump): seeded byte
//! soup and mutations of valid input must give values or typed errors, never a panic, keep
//! the receive buffers bounded, and anything accepted must survive a round trip.

use quama_hardware::can::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const ROUNDS: usize = 10_000;

/// Random bytes, biased towards the characters the protocols are made of.
fn soup(rng: &mut ChaCha8Rng, alphabet: &[u8], max_len: usize) -> Vec<u8> {
    let len = rng.gen_range(0..=max_len);
    (0..len)
        .map(
            |_| {
                if rng.gen_bool(0.8) {
                    alphabet[rng.gen_range(0..alphabet.len())]
                } else {
                    rng.gen()
                }
            },
        )
        .collect()
}

/// A valid sample with one to three random edits: flip, insert, delete, truncate.
fn mutate(rng: &mut ChaCha8Rng, sample: &[u8], alphabet: &[u8]) -> Vec<u8> {
    let mut out = sample.to_vec();
    for _ in 0..rng.gen_range(1..=3) {
        let at = rng.gen_range(0..=out.len());
        let byte =
            if rng.gen_bool(0.7) { alphabet[rng.gen_range(0..alphabet.len())] } else { rng.gen() };
        match rng.gen_range(0..4) {
            0 if at < out.len() => out[at] = byte,
            1 => out.insert(at, byte),
            2 if at < out.len() => {
                out.remove(at);
            }
            _ => out.truncate(at),
        }
    }
    out
}

#[test]
fn slcan_decoder_survives_random_input() {
    let alphabet = b"tTrRzZdDSOC0123456789abcdefABCDEF\r\x07\n";
    let samples: [&[u8]; 4] =
        [b"t18153930000001\r", b"T1234ABCD20102\r", b"r6010\r", b"t1811FF1A2B\r"];
    let mut rng = ChaCha8Rng::seed_from_u64(404);
    let (mut frames, mut errors) = (0, 0);
    for round in 0..ROUNDS {
        let input = if round % 2 == 0 {
            soup(&mut rng, alphabet, 120)
        } else {
            mutate(&mut rng, samples[round / 2 % samples.len()], alphabet)
        };
        let mut buf = Vec::new();
        for chunk in input.chunks(rng.gen_range(1..=16)) {
            buf.extend_from_slice(chunk);
            loop {
                let before = buf.len();
                match slcan::decode(&mut buf) {
                    Ok(None) => break,
                    Ok(Some(slcan::SlcanMessage::Frame { frame, .. })) => {
                        frames += 1;
                        let mut again = slcan::encode_frame(&frame);
                        assert!(matches!(
                            slcan::decode(&mut again),
                            Ok(Some(slcan::SlcanMessage::Frame { frame: back, .. })) if back == frame
                        ));
                    }
                    Ok(Some(_)) => {}
                    Err(_) => errors += 1,
                }
                assert!(buf.len() < before, "every decoded message consumes input");
            }
            assert!(buf.len() <= slcan::MAX_LINE_LEN + 16, "buffer bounded, was {}", buf.len());
        }
    }
    assert!(
        frames > 300 && errors > 1000,
        "the inputs reach both outcomes: {frames} frames, {errors} errors"
    );
}

#[test]
fn socketcand_decoder_survives_random_input() {
    let alphabet = b"<> frame send hi ok error open rawmode 0123456789abcdefABCDEF.";
    let samples: [&[u8]; 4] = [
        b"< frame 181 1700000000.000000 3930000001 >",
        b"< send 181 5 3a e2 1 0 1 >",
        b"< frame 00000181 23.424242 11 22 3 >",
        b"< hi >< ok >",
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let (mut frames, mut errors) = (0, 0);
    for round in 0..ROUNDS {
        let input = if round % 2 == 0 {
            soup(&mut rng, alphabet, 300)
        } else {
            mutate(&mut rng, samples[round / 2 % samples.len()], alphabet)
        };
        let mut buf = Vec::new();
        for chunk in input.chunks(rng.gen_range(1..=32)) {
            buf.extend_from_slice(chunk);
            loop {
                let before = buf.len();
                match socketcand::decode(&mut buf) {
                    Ok(None) => break,
                    Ok(Some(socketcand::SocketcandMessage::Frame { frame, .. })) => {
                        frames += 1;
                        let mut again = socketcand::encode_frame(&frame, 1).unwrap();
                        assert!(matches!(
                            socketcand::decode(&mut again),
                            Ok(Some(socketcand::SocketcandMessage::Frame { frame: back, .. })) if back == frame
                        ));
                    }
                    Ok(Some(socketcand::SocketcandMessage::Send(frame))) => {
                        frames += 1;
                        let mut again = socketcand::encode_send(&frame).unwrap();
                        assert_eq!(
                            socketcand::decode(&mut again).unwrap(),
                            Some(socketcand::SocketcandMessage::Send(frame))
                        );
                    }
                    Ok(Some(_)) => {}
                    Err(_) => errors += 1,
                }
                assert!(buf.len() < before, "every decoded message consumes input");
            }
            assert!(
                buf.len() <= socketcand::MAX_MESSAGE_LEN + 32,
                "buffer bounded, was {}",
                buf.len()
            );
        }
    }
    assert!(
        frames > 200 && errors > 1000,
        "the inputs reach both outcomes: {frames} frames, {errors} errors"
    );
}

#[test]
fn candump_parser_survives_random_input() {
    let alphabet = b"() .#Rr TtcanA0123456789abcdefABCDEF\n";
    let samples: [&[u8]; 5] = [
        b"(1700000000.000000) can0 181#0A1B2C3D00000000 R",
        b"(0.5) vcan0 001#8d00100100820100",
        b"(12.1234567) can1 601#R4 T",
        b"(1.0) can0 1234ABCD#00 r",
        b"(1.0) can0 20000080#0000000000000000",
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(97);
    let (mut records, mut errors) = (0, 0);
    for round in 0..ROUNDS {
        let line = if round % 2 == 0 {
            soup(&mut rng, alphabet, 80)
        } else {
            mutate(&mut rng, samples[round / 2 % samples.len()], alphabet)
        };
        match candump::parse_line(&line) {
            Ok(record) => {
                records += 1;
                let text = record.to_string();
                assert_eq!(candump::parse_line(text.as_bytes()).as_ref(), Ok(&record), "{text}");
            }
            Err(_) => errors += 1,
        }
    }
    assert!(
        records > 300 && errors > 1000,
        "the inputs reach both outcomes: {records} records, {errors} errors"
    );
}

#[test]
fn candump_reader_survives_random_streams() {
    let alphabet = b"() .#R can0 0123456789ABCDEF\n\n";
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..500 {
        let stream = soup(&mut rng, alphabet, 2_000);
        let lines = stream.split(|&b| b == b'\n').count();
        let results: Vec<_> = candump::LogReader::new(&stream[..]).collect();
        assert!(results.len() <= lines);
        for result in results {
            if let Err(
                candump::LogError::Line { line_no, .. }
                | candump::LogError::LineTooLong { line_no, .. },
            ) = result
            {
                assert!((1..=lines).contains(&line_no));
            }
        }
    }
}
