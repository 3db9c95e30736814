//! Bench of the whole host pipeline without network: gateway bytes in -> pose JSON out
//! (filled in below as the simulator's bytes become available).
fn main() {
    divan::main();
}
