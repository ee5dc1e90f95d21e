//! Cost of the xArm codecs on the hot paths: decoding a move-line request (the simulated
//! controller, per command), decoding a rich report packet (a client, 10 Hz per stream) and
//! encoding one (the server, per packet per stream).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use quama_hardware::xarm::frame::{decode_request, Request};
use quama_hardware::xarm::params::{MoveLine, WirePose};
use quama_hardware::xarm::report::{Report, ReportDecoder, ReportKind};

fn codecs(c: &mut Criterion) {
    let ml = MoveLine::to(WirePose([300.0, 0.0, 200.0, 3.0, 0.0, 0.0]), 100.0, 2000.0);
    let request = Request { tid: 7, pid: 3, reg: 21, params: ml.encode() }.encode();
    c.bench_function("xarm decode move-line request", |b| {
        b.iter(|| {
            let (req, _) = decode_request(black_box(&request)).unwrap().unwrap();
            MoveLine::decode(&req.params).unwrap()
        })
    });
    let report = Report::default();
    let packet = report.encode(ReportKind::Rich);
    c.bench_function("xarm decode rich report", |b| {
        b.iter(|| ReportDecoder::new(ReportKind::Rich).decode(black_box(&packet)).unwrap())
    });
    c.bench_function("xarm encode rich report", |b| {
        b.iter(|| black_box(&report).encode(ReportKind::Rich))
    });
}

criterion_group!(benches, codecs);
criterion_main!(benches);
