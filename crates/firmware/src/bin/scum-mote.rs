//! SCuM-3C chip glue for the lighthouse mote (thumbv6m-none-eabi, feature `chip`): GPIO edge
//! interrupts timestamped with the RF timer feed [`lighthouse_firmware::Mote::on_edge`], an
//! RF-timer compare interrupt calls [`lighthouse_firmware::Mote::poll`], and the 802.15.4 radio
//! sends the frames. All logic is in the library.
//!
//! Register addresses, bits and interrupt numbers come from the public PisterLab
//! `scum-test-code` repository (files named at each constant). What this glue does NOT do (it
//! needs the per-chip analog scan chain (ASC) values that scum-test-code's
//! `initialize_mote_lighthouse()` in `scm_v3c/lighthouse.c` programs by hand): select the HF clock
//! as RF-timer source, set the LDO voltages, route the optical receiver to the GPIO inputs
//! (`GPI_control(0,0,1,0)`, `GPI_enables(0xFF08)`), and tune the LO to the TX channel
//! (`LC_FREQCHANGE` / `LC_monotonic`). Those steps are `board_init`'s job, left empty here: they
//! belong to the chip's calibration tooling, which knows each chip's codes.
#![cfg_attr(target_os = "none", no_std)]
#![cfg_attr(target_os = "none", no_main)]
#![deny(unsafe_code)]

/// On a host (e.g. `cargo clippy --all-features`) there is no chip: say how to build it.
#[cfg(not(target_os = "none"))]
fn main() {
    eprintln!("scum-mote is the SCuM chip binary: build it with --target thumbv6m-none-eabi");
    std::process::exit(2);
}

#[cfg(target_os = "none")]
mod chip {
    use core::cell::UnsafeCell;
    use core::sync::atomic::{AtomicBool, Ordering};
    use cortex_m_rt::entry;
    use lighthouse_firmware::{Mote, MoteConfig, Radio, RadioError};
    use panic_halt as _;

    /// Memory-mapped registers, `scm_v3c/Memory_Map.h` unless noted.
    mod reg {
        /// `AHB_RF_BASE`: the radio controller.
        pub const AHB_RF_BASE: usize = 0x4000_0000;
        pub const RFCONTROLLER_CONTROL: usize = AHB_RF_BASE;
        pub const RFCONTROLLER_TX_DATA_ADDR: usize = AHB_RF_BASE + 0x08;
        pub const RFCONTROLLER_TX_PACK_LEN: usize = AHB_RF_BASE + 0x0C;
        pub const RFCONTROLLER_INT: usize = AHB_RF_BASE + 0x10;
        pub const RFCONTROLLER_INT_CONFIG: usize = AHB_RF_BASE + 0x14;
        pub const RFCONTROLLER_INT_CLEAR: usize = AHB_RF_BASE + 0x18;
        pub const RFCONTROLLER_ERROR_CONFIG: usize = AHB_RF_BASE + 0x20;
        /// `RFCONTROLLER_REG__CONTROL` operations.
        pub const TX_LOAD: u32 = 0x01;
        pub const TX_SEND: u32 = 0x02;
        /// `RFCONTROLLER_REG__INT_CONFIG` enables (as `radio_init()` in `scm_v3c/radio.c`).
        pub const TX_LOAD_DONE_INT_EN: u32 = 0x0001;
        pub const TX_SEND_DONE_INT_EN: u32 = 0x0004;
        /// `RFCONTROLLER_REG__INT` flags.
        pub const TX_LOAD_DONE_INT: u32 = 0x01;
        pub const TX_SEND_DONE_INT: u32 = 0x04;

        /// `AHB_RFTIMER_BASE`: the RF timer, the mote's only clock (crystal-free, FACTS.md §3).
        pub const AHB_RFTIMER_BASE: usize = 0x4200_0000;
        pub const RFTIMER_CONTROL: usize = AHB_RFTIMER_BASE;
        pub const RFTIMER_COUNTER: usize = AHB_RFTIMER_BASE + 0x04;
        pub const RFTIMER_MAX_COUNT: usize = AHB_RFTIMER_BASE + 0x08;
        pub const RFTIMER_COMPARE0: usize = AHB_RFTIMER_BASE + 0x10;
        pub const RFTIMER_COMPARE0_CONTROL: usize = AHB_RFTIMER_BASE + 0x30;
        pub const RFTIMER_INT: usize = AHB_RFTIMER_BASE + 0x70;
        pub const RFTIMER_INT_CLEAR: usize = AHB_RFTIMER_BASE + 0x74;
        /// `RFTIMER_REG__CONTROL`: enable | interrupt enable | count reset (`0x7` in
        /// `initialize_mote_lighthouse()`, `scm_v3c/lighthouse.c`, and `rftimer_init()`).
        pub const RFTIMER_CONTROL_RUN: u32 = 0x07;
        /// `RFTIMER_COMPARE_ENABLE | RFTIMER_COMPARE_INTERRUPT_ENABLE`.
        pub const RFTIMER_COMPARE_ARM: u32 = 0x03;

        /// `APB_ANALOG_CFG_BASE` registers, 0x40000 apart.
        pub const ANALOG_CFG_REG_10: usize = 0x5200_0000 + 0x28_0000;
        pub const ANALOG_CFG_REG_16: usize = 0x5200_0000 + 0x40_0000;
        /// `radio_txEnable()` (`scm_v3c/radio.c`): LO, PA and AUX LDOs on; polyphase off and mixer
        /// disabled for TX. `radio_rfOff()`: all LDOs off.
        pub const LDO_TX_ON: u32 = 0x0028;
        pub const POLYPHASE_OFF_MIXER_OFF: u32 = 0x6;
        pub const LDO_ALL_OFF: u32 = 0x0000;

        /// Cortex-M0 NVIC (`0xE000E100` is what `Reset_Handler` in `scm_v3c/cm0dsasm.s` writes;
        /// `Memory_Map.h` has ICPR `0xE000E280`; ICER is the architectural `0xE000E180`).
        pub const NVIC_ISER: usize = 0xE000_E100;
        pub const NVIC_ICER: usize = 0xE000_E180;
        pub const NVIC_ICPR: usize = 0xE000_E280;
    }

    /// SCuM interrupt numbers: the order of the external vectors in `scm_v3c/cm0dsasm.s`
    /// (UART, GPIO3 debounced, optical IRQ in, ADC, -, -, RF, RFTIMER, raw chips start value, raw
    /// chips 32, -, optical SFD, GPIO8 active high, GPIO9 active low, GPIO10 active low, -). The
    /// masks agree with `ISER = 0x40` (RF) and `0x80` (RF timer) in `radio.c` / `rftimer.c` and
    /// `GPIO8_HIGH_INT 0x1000`, `GPIO9_LOW_INT 0x2000` in `scm_v3c/lighthouse.h`.
    mod irq {
        pub const RF: u32 = 1 << 6;
        pub const RFTIMER: u32 = 1 << 7;
        /// The receiver output is wired to GPIO8 (active-high level interrupt) and GPIO9
        /// (active-low level interrupt); like `lh_int_cb()` in `lighthouse.c`, each handler disables
        /// itself and arms the other, which turns the two level interrupts into edge events.
        pub const GPIO8_HIGH: u32 = 1 << 12;
        pub const GPIO9_LOW: u32 = 1 << 13;
    }

    /// The tick rate the mote assumes: the RF timer was measured at ~10.82 MHz (scum-test-code's
    /// `HCLOCK_ERROR 924/1000` scaling of its 10 MHz windows; FACTS.md §3). The host estimates the
    /// real rate from the 120 Hz slot cadence, so this only has to be close enough to classify.
    const NOMINAL_TICK_HZ: u32 = 10_820_000;

    /// The mote's EUI-64 (SCuM has no factory address): set at build time with
    /// `LIGHTHOUSE_MOTE_EUI64=<16 hex digits>`; a fixed test address otherwise.
    const MOTE_EUI64: u64 = match option_env!("LIGHTHOUSE_MOTE_EUI64") {
        Some(hex) => parse_hex_u64(hex),
        None => 0x5343_554d_0000_0001, // "SCUM" 0001
    };

    /// `RADIO_APPENDS_FCS`: the SCuM radio appends the 2-byte CRC itself (FACTS.md §3; the seed sends
    /// its 9-byte packet with `radio_loadPacket(9)`), so the FCS the library computed is not loaded.
    const RADIO_APPENDS_FCS: bool = true;

    /// Poll period for [`Mote::poll`] (about 2 ms: a quarter of a slot).
    const POLL_TICKS: u32 = NOMINAL_TICK_HZ / 500;

    /// Upper bound of busy-wait iterations for the radio to load a packet (the seed waits ~1000
    /// loop iterations before `radio_txNow()`).
    const TX_LOAD_SPIN: u32 = 20_000;

    const fn parse_hex_u64(s: &str) -> u64 {
        let b = s.as_bytes();
        let mut i = 0;
        let mut v: u64 = 0;
        while i < b.len() {
            let d = match b[i] {
                c @ b'0'..=b'9' => c - b'0',
                c @ b'a'..=b'f' => c - b'a' + 10,
                c @ b'A'..=b'F' => c - b'A' + 10,
                _ => panic!("LIGHTHOUSE_MOTE_EUI64 must be hex"),
            };
            v = (v << 4) | d as u64;
            i += 1;
        }
        v
    }

    #[allow(unsafe_code)]
    fn write(addr: usize, value: u32) {
        // SAFETY: `addr` is one of the documented SCuM / Cortex-M0 register addresses above.
        unsafe { core::ptr::write_volatile(addr as *mut u32, value) }
    }

    #[allow(unsafe_code)]
    fn read(addr: usize) -> u32 {
        // SAFETY: as for `write`.
        unsafe { core::ptr::read_volatile(addr as *const u32) }
    }

    fn now() -> u32 {
        read(reg::RFTIMER_COUNTER)
    }

    /// State shared by the interrupt handlers. Invariant: `main` initialises it before enabling any
    /// interrupt and never touches it afterwards; the handlers that use it (GPIO8, GPIO9, RF timer,
    /// RF) all run at the reset priority 0, and Cortex-M handlers of equal priority never preempt
    /// each other, so at most one `&mut` exists at a time.
    struct IsrShared<T>(UnsafeCell<T>);

    #[allow(unsafe_code)]
    // SAFETY: see the invariant on the type; the chip has one core.
    unsafe impl<T> Sync for IsrShared<T> {}

    impl<T> IsrShared<T> {
        const fn new(value: T) -> Self {
            IsrShared(UnsafeCell::new(value))
        }
        #[allow(unsafe_code, clippy::mut_from_ref)]
        fn get(&self) -> &mut T {
            // SAFETY: see the invariant on the type.
            unsafe { &mut *self.0.get() }
        }
    }

    /// The radio's DMA reads the frame from RAM: 4-byte aligned (`radio_tx_buffer` in `radio.c`).
    #[repr(C, align(4))]
    struct TxBuffer([u8; 128]);

    static MOTE: IsrShared<Option<Mote>> = IsrShared::new(None);
    static TX_BUFFER: IsrShared<TxBuffer> = IsrShared::new(TxBuffer([0; 128]));
    static TX_BUSY: AtomicBool = AtomicBool::new(false);

    /// The SCuM 802.15.4 transmitter, driven as `radio_loadPacket` / `radio_txEnable` /
    /// `radio_txNow` in `scm_v3c/radio.c` do.
    struct ScumRadio;

    impl Radio for ScumRadio {
        fn transmit(&mut self, psdu: &[u8]) -> Result<(), RadioError> {
            if TX_BUSY.load(Ordering::Relaxed) {
                return Err(RadioError::Busy);
            }
            let len = if RADIO_APPENDS_FCS {
                psdu.len().saturating_sub(2)
            } else {
                psdu.len()
            };
            let buffer = TX_BUFFER.get();
            let Some(dst) = buffer.0.get_mut(..len) else {
                return Err(RadioError::Failed);
            };
            dst.copy_from_slice(&psdu[..len]);
            TX_BUSY.store(true, Ordering::Relaxed);
            // radio_txEnable()
            write(reg::ANALOG_CFG_REG_16, reg::POLYPHASE_OFF_MIXER_OFF);
            write(reg::ANALOG_CFG_REG_10, reg::LDO_TX_ON);
            // radio_loadPacket()
            write(reg::RFCONTROLLER_TX_DATA_ADDR, buffer.0.as_ptr() as u32);
            write(reg::RFCONTROLLER_TX_PACK_LEN, len as u32);
            write(reg::RFCONTROLLER_CONTROL, reg::TX_LOAD);
            let mut spin = 0;
            while read(reg::RFCONTROLLER_INT) & reg::TX_LOAD_DONE_INT == 0 {
                spin += 1;
                if spin > TX_LOAD_SPIN {
                    write(reg::ANALOG_CFG_REG_10, reg::LDO_ALL_OFF);
                    TX_BUSY.store(false, Ordering::Relaxed);
                    return Err(RadioError::Failed);
                }
            }
            write(reg::RFCONTROLLER_INT_CLEAR, reg::TX_LOAD_DONE_INT);
            // radio_txNow(); the RF interrupt turns the LDOs off when the frame is out
            write(reg::RFCONTROLLER_CONTROL, reg::TX_SEND);
            Ok(())
        }
    }

    fn with_mote(f: impl FnOnce(&mut Mote, &mut ScumRadio)) {
        if let Some(mote) = MOTE.get().as_mut() {
            f(mote, &mut ScumRadio);
        }
    }

    /// An edge of the optical receiver to `level`: timestamp first, then swap the level
    /// interrupts (disable this one, clear and enable the other's), then feed the mote. Inlined
    /// into each handler, so the timestamp is taken as early as before.
    #[inline(always)]
    fn on_photodiode_edge(level: bool, this: u32, other: u32) {
        let tick = now();
        write(reg::NVIC_ICER, this);
        write(reg::NVIC_ICPR, other);
        write(reg::NVIC_ISER, other);
        with_mote(|mote, radio| {
            mote.on_edge(tick, level, radio);
            arm_for_tx(mote);
        });
    }

    /// Optical receiver went high.
    extern "C" fn gpio8_active_high() {
        on_photodiode_edge(true, irq::GPIO8_HIGH, irq::GPIO9_LOW);
    }

    /// Optical receiver went low.
    extern "C" fn gpio9_active_low() {
        on_photodiode_edge(false, irq::GPIO9_LOW, irq::GPIO8_HIGH);
    }

    /// RF timer compare 0: let time pass in the mote, re-arm.
    extern "C" fn rftimer() {
        let flags = read(reg::RFTIMER_INT);
        write(reg::RFTIMER_INT_CLEAR, flags);
        let tick = now();
        write(reg::RFTIMER_COMPARE0, tick.wrapping_add(POLL_TICKS));
        write(reg::RFTIMER_COMPARE0_CONTROL, reg::RFTIMER_COMPARE_ARM);
        with_mote(|mote, radio| {
            mote.poll(tick, radio);
            arm_for_tx(mote);
        });
    }

    /// A frame waits for its random transmit delay (`Mote::tx_due_tick`): if it is due before the
    /// armed poll, move the compare to its tick so it leaves on time.
    fn arm_for_tx(mote: &Mote) {
        let Some(due) = mote.tx_due_tick() else {
            return;
        };
        let now = now();
        let armed = read(reg::RFTIMER_COMPARE0);
        // both ahead of `now` (wrapping), the due tick first
        if due.wrapping_sub(now) < armed.wrapping_sub(now) {
            write(reg::RFTIMER_COMPARE0, due);
            write(reg::RFTIMER_COMPARE0_CONTROL, reg::RFTIMER_COMPARE_ARM);
        }
    }

    /// Radio controller: a frame went out, power the transmitter down.
    extern "C" fn rf() {
        let flags = read(reg::RFCONTROLLER_INT);
        write(reg::RFCONTROLLER_INT_CLEAR, flags);
        if flags & reg::TX_SEND_DONE_INT != 0 {
            write(reg::ANALOG_CFG_REG_10, reg::LDO_ALL_OFF);
            TX_BUSY.store(false, Ordering::Relaxed);
        }
    }

    #[allow(unsafe_code)]
    unsafe extern "C" {
        /// cortex-m-rt's default handler (an infinite loop unless the program overrides it).
        fn DefaultHandler();
    }

    /// One entry of the device part of the vector table.
    #[repr(C)]
    pub union Vector {
        handler: unsafe extern "C" fn(),
        reserved: usize,
    }

    /// The 16 SCuM device interrupts, in the order of `scm_v3c/cm0dsasm.s`.
    #[allow(unsafe_code)]
    #[unsafe(link_section = ".vector_table.interrupts")]
    #[unsafe(no_mangle)]
    pub static __INTERRUPTS: [Vector; 16] = [
        Vector {
            handler: DefaultHandler,
        }, // 0 UART
        Vector {
            handler: DefaultHandler,
        }, // 1 GPIO3 active high debounced
        Vector {
            handler: DefaultHandler,
        }, // 2 optical IRQ in
        Vector {
            handler: DefaultHandler,
        }, // 3 ADC
        Vector { reserved: 0 },      // 4
        Vector { reserved: 0 },      // 5
        Vector { handler: rf },      // 6 RF
        Vector { handler: rftimer }, // 7 RFTIMER
        Vector {
            handler: DefaultHandler,
        }, // 8 raw chips start value
        Vector {
            handler: DefaultHandler,
        }, // 9 raw chips 32
        Vector { reserved: 0 },      // 10
        Vector {
            handler: DefaultHandler,
        }, // 11 optical SFD
        Vector {
            handler: gpio8_active_high,
        }, // 12 GPIO8 active high
        Vector {
            handler: gpio9_active_low,
        }, // 13 GPIO9 active low
        Vector {
            handler: DefaultHandler,
        }, // 14 GPIO10 active low
        Vector { reserved: 0 },      // 15
    ];

    /// Analog configuration that needs the chip's calibrated ASC values (see the file docs): not
    /// done here. The program assumes a bootloader or calibration step left the chip with the RF
    /// timer on the HF clock, the LDOs up, the optical receiver routed to GPIO8/9 and the LO tuned.
    fn board_init() {}

    #[entry]
    fn main() -> ! {
        board_init();
        // RF timer: free-running over the full 32 bits (`initialize_mote_lighthouse()`)
        write(reg::RFTIMER_MAX_COUNT, 0xFFFF_FFFF);
        write(reg::RFTIMER_CONTROL, reg::RFTIMER_CONTROL_RUN);
        // radio: load-done and send-done interrupts (`radio_init()`), no RX errors needed
        write(
            reg::RFCONTROLLER_INT_CONFIG,
            reg::TX_LOAD_DONE_INT_EN | reg::TX_SEND_DONE_INT_EN,
        );
        write(reg::RFCONTROLLER_ERROR_CONFIG, 0);

        *MOTE.get() = Some(Mote::new(MoteConfig::new(MOTE_EUI64, NOMINAL_TICK_HZ)));

        write(reg::RFTIMER_COMPARE0, now().wrapping_add(POLL_TICKS));
        write(reg::RFTIMER_COMPARE0_CONTROL, reg::RFTIMER_COMPARE_ARM);
        write(reg::NVIC_ICPR, irq::GPIO8_HIGH | irq::GPIO9_LOW);
        write(reg::NVIC_ISER, irq::GPIO8_HIGH | irq::RF | irq::RFTIMER);
        loop {
            #[allow(unsafe_code)]
            // SAFETY: `wfi` only waits for an interrupt.
            unsafe {
                core::arch::asm!("wfi")
            };
        }
    }
}
