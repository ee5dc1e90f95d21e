//! Cost of decoding one load-cell frame in each text format the CAN driver reads.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use quama_hardware::can::{candump, slcan, socketcand};

fn codecs(c: &mut Criterion) {
    c.bench_function("slcan decode TPDO line", |b| {
        b.iter(|| {
            let mut buf = black_box(b"t18153930000001\r").to_vec();
            slcan::decode(&mut buf).unwrap()
        })
    });
    c.bench_function("socketcand decode frame", |b| {
        b.iter(|| {
            let mut buf = black_box(b"< frame 181 1700000000.000000 3930000001 >").to_vec();
            socketcand::decode(&mut buf).unwrap()
        })
    });
    c.bench_function("candump parse line", |b| {
        b.iter(|| {
            candump::parse_line(black_box(b"(1700000000.000000) can0 181#3930000001 R")).unwrap()
        })
    });
}

criterion_group!(benches, codecs);
criterion_main!(benches);
