//! Random input against the MT-SICS line decoder, reply parser, client and server: seeded,
//! so a failure reproduces. (The `fuzz/` crate runs the parser under libFuzzer as well.)
//! Nothing may panic, every parsed weight is finite, every client call ends in a value or a
//! typed error within its deadline, and the server keeps answering after garbage.

use std::time::Duration;

use quama_hardware::mtsics::codec::LineDecoder;
use quama_hardware::mtsics::reply::{parse_reply, Body, Reply};
use quama_hardware::mtsics::server::run_physics;
use quama_hardware::mtsics::{
    serve_connection, ClientConfig, LagBalance, LagBalanceConfig, MtSicsClient, ServerConfig,
    SharedBalance, Weighing,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};

const VALID: &[&str] = &[
    "S S      12.34 g",
    "S D -0.0012 g",
    "SI S 1.5 kg",
    "S +",
    "S -",
    "S I",
    "T S 100.00 g",
    "TI D 3.0 g",
    "Z A",
    "ZI S",
    "ZI D",
    "ZI A",
    "@ A",
    "I4 A \"B123456789\"",
    "I2 A \"XS204 Excellence 220.0090 g\"",
    "ES",
    "ET",
    "EL",
    "I0 B 0 \"I0\"",
];

fn random_bytes(rng: &mut ChaCha8Rng, max: usize) -> Vec<u8> {
    let len = rng.gen_range(0..max);
    (0..len)
        .map(|_| match rng.gen_range(0..4) {
            // Bias towards the bytes that matter to the grammar.
            0 => *b" \r\n\"SDAIBL+-.0123456789g".get(rng.gen_range(0..23)).unwrap_or(&b' '),
            _ => rng.gen(),
        })
        .collect()
}

fn mutate(rng: &mut ChaCha8Rng, line: &str) -> Vec<u8> {
    let mut bytes = line.as_bytes().to_vec();
    for _ in 0..rng.gen_range(1..4) {
        match rng.gen_range(0..4) {
            0 if !bytes.is_empty() => {
                let i = rng.gen_range(0..bytes.len());
                bytes[i] ^= 1 << rng.gen_range(0..8);
            }
            1 => {
                let i = rng.gen_range(0..=bytes.len());
                bytes.insert(i, rng.gen());
            }
            2 if !bytes.is_empty() => {
                let i = rng.gen_range(0..bytes.len());
                bytes.truncate(i);
            }
            _ => bytes.extend_from_slice(b"\r\n"),
        }
    }
    bytes
}

fn check_reply(reply: &Reply) {
    if let Reply::Response { body: Body::Weight { value, unit }, .. } = reply {
        assert!(value.is_finite() && !unit.is_empty(), "{reply:?}");
    }
}

#[test]
fn decoder_and_parser_survive_random_and_mutated_bytes() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5105);
    let mut parsed = 0usize;
    for round in 0..5000 {
        let bytes = if round % 2 == 0 {
            random_bytes(&mut rng, 300)
        } else {
            let valid = VALID[rng.gen_range(0..VALID.len())];
            mutate(&mut rng, valid)
        };
        if let Ok(text) = std::str::from_utf8(&bytes) {
            if let Ok(reply) = parse_reply(text) {
                check_reply(&reply);
                parsed += 1;
            }
        }
        let mut decoder = LineDecoder::new();
        let mut rest = &bytes[..];
        while !rest.is_empty() {
            let take = rng.gen_range(1..=rest.len());
            decoder.push(&rest[..take]);
            rest = &rest[take..];
            for _ in 0..64 {
                match decoder.next_line() {
                    Ok(Some(line)) => {
                        assert!(line.len() <= quama_hardware::mtsics::codec::MAX_LINE_BYTES);
                        if let Ok(reply) = parse_reply(&line) {
                            check_reply(&reply);
                        }
                    }
                    Ok(None) => break,
                    Err(_) => {}
                }
            }
        }
    }
    // The mutations leave enough replies intact for the check to mean something.
    assert!(parsed > 200, "only {parsed} inputs parsed");
}

#[tokio::test(start_paused = true)]
async fn client_ends_every_call_on_a_peer_that_answers_garbage() {
    let mut rng = ChaCha8Rng::seed_from_u64(0xBA1A);
    for _ in 0..150 {
        let (client_end, mut peer_end) = tokio::io::duplex(1 << 16);
        let mut peer_rng = ChaCha8Rng::seed_from_u64(rng.gen());
        let peer = tokio::spawn(async move {
            let mut buf = [0u8; 256];
            // Answer each chunk the client writes with random bytes, sometimes a valid line;
            // at random stall or hang up.
            loop {
                match peer_end.read(&mut buf).await {
                    Ok(n) if n > 0 => {}
                    _ => return,
                }
                match peer_rng.gen_range(0..10) {
                    0 => return,
                    1 => continue,
                    2..=4 => {
                        let line = VALID[peer_rng.gen_range(0..VALID.len())];
                        let _ = peer_end.write_all(format!("{line}\r\n").as_bytes()).await;
                    }
                    _ => {
                        let bytes = random_bytes(&mut peer_rng, 200);
                        let _ = peer_end.write_all(&bytes).await;
                    }
                }
            }
        });
        let config = ClientConfig {
            reply_timeout: Duration::from_millis(200),
            stable_timeout: Duration::from_millis(400),
        };
        let mut client = MtSicsClient::new(client_end, config);
        for _ in 0..8 {
            let call = rng.gen_range(0..8);
            let outcome = tokio::time::timeout(Duration::from_secs(60), async {
                match call {
                    0 => client.weight_now().await.map(Some),
                    1 => client.weight_stable().await.map(Some),
                    2 => client.tare().await.map(|_| None),
                    3 => client.zero_now().await.map(|_| None),
                    4 => client.serial_number().await.map(|_| None),
                    5 => client.reset().await.map(|_| None),
                    6 => match client.start_streaming().await {
                        Ok(()) => client.latest_streamed().await.map(Some),
                        Err(e) => Err(e),
                    },
                    _ => client.stop_streaming().await.map(|_| None),
                }
            })
            .await
            .expect("a client call hung");
            if let Ok(Some(Weighing::Stable { grams } | Weighing::Dynamic { grams })) = outcome {
                assert!(grams.is_finite());
            }
        }
        drop(client);
        peer.await.unwrap();
    }
}

#[tokio::test(start_paused = true)]
async fn server_keeps_answering_after_garbage() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5E4E);
    let balance = SharedBalance::new(Box::new(LagBalance::new(LagBalanceConfig::default())));
    tokio::spawn(run_physics(
        balance.clone(),
        quama_station::WallClock::new(),
        Duration::from_millis(10),
    ));
    for _ in 0..100 {
        let (client, server) = tokio::io::duplex(1 << 16);
        let task = tokio::spawn(serve_connection(server, balance.clone(), ServerConfig::default()));
        let (read, mut write) = tokio::io::split(client);
        let mut reader = BufReader::new(read);
        let garbage = random_bytes(&mut rng, 400);
        write.write_all(&garbage).await.unwrap();
        // A reset drops whatever the garbage left pending, then I4 must be answered.
        write.write_all(b"\r\n@\r\nI4\r\n").await.unwrap();
        let answered = tokio::time::timeout(Duration::from_secs(30), async {
            let mut line = String::new();
            loop {
                line.clear();
                if reader.read_line(&mut line).await.unwrap() == 0 {
                    return false;
                }
                if line == "I4 A \"QD00000001\"\r\n" {
                    // The reset's answer and the I4's are the same line: wait for both.
                    line.clear();
                    reader.read_line(&mut line).await.unwrap();
                    if line == "I4 A \"QD00000001\"\r\n" {
                        return true;
                    }
                }
            }
        })
        .await
        .expect("server stopped answering");
        assert!(answered, "server closed after {garbage:?}");
        drop(write);
        drop(reader);
        task.await.unwrap().unwrap();
    }
}
