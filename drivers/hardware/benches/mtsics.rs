//! MT-SICS costs: parsing one reply line, and one `SI` round trip between the client and
//! the simulated balance server over an in-memory stream (no network, so it measures the
//! protocol stack, not the link).

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use quama_hardware::mtsics::codec::LineDecoder;
use quama_hardware::mtsics::reply::parse_reply;
use quama_hardware::mtsics::{
    serve_connection, ClientConfig, LagBalance, LagBalanceConfig, MtSicsClient, ServerConfig,
    SharedBalance,
};

fn parsing(c: &mut Criterion) {
    c.bench_function("mtsics parse_reply weight line", |b| {
        b.iter(|| parse_reply(std::hint::black_box("S S      12.34 g")))
    });
    c.bench_function("mtsics decode+parse 10 lines", |b| {
        let bytes = "S D      12.34 g\r\n".repeat(10);
        b.iter(|| {
            let mut decoder = LineDecoder::new();
            decoder.push(std::hint::black_box(bytes.as_bytes()));
            let mut n = 0;
            while let Ok(Some(line)) = decoder.next_line() {
                n += usize::from(parse_reply(&line).is_ok());
            }
            n
        })
    });
}

fn round_trip(c: &mut Criterion) {
    let runtime =
        tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    let mut client = runtime.block_on(async {
        let balance = SharedBalance::new(Box::new(LagBalance::new(LagBalanceConfig::default())));
        balance.set_pan_load_g(10.0);
        for _ in 0..300 {
            balance.step(0.01);
        }
        let (client, server) = tokio::io::duplex(4096);
        tokio::spawn(serve_connection(server, balance, ServerConfig::default()));
        MtSicsClient::new(
            client,
            ClientConfig { reply_timeout: Duration::from_secs(5), ..ClientConfig::default() },
        )
    });
    c.bench_function("mtsics SI round trip in memory", |b| {
        b.iter(|| runtime.block_on(client.weight_now()).expect("SI"))
    });
}

criterion_group!(benches, parsing, round_trip);
criterion_main!(benches);
