"""I2C1 in master mode (RM0368 §18.3.3, registers §18.6) with an MPU-6050 on the bus
(InvenSense PS-MPU-6000A / RM-MPU-6000A: address 0x68, WHO_AM_I 0x75 = 0x68, PWR_MGMT_1 0x6B
resets to 0x40 = asleep, ACCEL_XOUT_H 0x3B and the five registers after it, auto-increment).

Time is the bus's: a byte is 9 SCL periods of the clock CCR and FREQ give (fast mode, duty
2:1: Thigh = CCR, Tlow = 2 CCR APB1 periods), a START or STOP one period. The master's flags
follow the RM's event sequences: SB after START; ADDR (or AF) after the address byte; TXE
and BTF as the data register and the shift register empty; RXNE as bytes arrive, BTF with
SCL held low when a byte waits behind an unread one. Whether a received byte is ACKed is
CR1.ACK when its ninth clock comes.

Faults (the runner's `--fault`): `imu-nack` (nobody answers 0x68), `imu-wrong-id` (WHO_AM_I
0x70, an MPU-6500), `imu-unplugged` (the device leaves at `unplug_s`), `sda-stuck` (SDA held
low for ever: BUSY stays set, no START can be made)."""

from __future__ import annotations

from .memmap import Model

SR1_SB, SR1_ADDR, SR1_BTF, SR1_RXNE, SR1_TXE = 1, 2, 4, 64, 128
SR1_BERR, SR1_ARLO, SR1_AF = 256, 512, 1024
SR2_MSL, SR2_BUSY, SR2_TRA = 1, 2, 4
CR1_PE, CR1_START, CR1_STOP, CR1_ACK, CR1_SWRST = 1, 256, 512, 1024, 32768

ADDRESS = 0x68
WHO_AM_I = 0x68


class Mpu6050:
    def __init__(self, accel, who_am_i: int = WHO_AM_I):
        self.accel = accel  # t (s) -> (ax, ay, az) in counts
        self.mem = bytearray(128)
        self.mem[0x75] = who_am_i
        self.mem[0x6B] = 0x40  # PWR_MGMT_1: SLEEP after power-up
        self.ptr = 0
        self.first = True

    def begin(self, t: float, read: bool) -> None:
        self.first = not read
        if read and not self.mem[0x6B] & 0x40:  # awake: the data registers hold a 1 kHz sample
            ts = int(t * 1000) / 1000.0
            for k, v in enumerate(self.accel(ts)):
                v = max(-32768, min(32767, int(v))) & 0xFFFF
                self.mem[0x3B + 2 * k] = v >> 8
                self.mem[0x3C + 2 * k] = v & 0xFF

    def write_byte(self, b: int) -> None:
        if self.first:
            self.ptr = b & 0x7F
            self.first = False
        else:
            self.mem[self.ptr] = b
            self.ptr = (self.ptr + 1) & 0x7F

    def read_byte(self) -> int:
        b = self.mem[self.ptr]
        self.ptr = (self.ptr + 1) & 0x7F
        return b


class I2c(Model):
    def __init__(self, periph, machine, rcc, gpio, mpu: Mpu6050, fault: str = "",
                 unplug_s: float = 0.0):
        super().__init__(periph, machine)
        self.rcc, self.gpio, self.mpu = rcc, gpio, mpu
        self.fault, self.unplug_s = fault, unplug_s
        self.events: list = []  # (time, action) in time order
        self.master = False
        self.rx = False
        self.shift_busy = False
        self.dr_full = False  # transmitter: a byte waits in DR
        self.rx_wait = None  # receiver: a byte in the shift register behind an unread DR
        self.sr1_read = False
        self.acked_last = False
        self.stop_pending = False
        self.tx: dict | None = None  # the transaction on the bus
        self.log: list[dict] = []  # finished transactions
        self.bytes_rx = 0
        self.last_rx: dict | None = None

    # --- the bus ----------------------------------------------------------------------------
    def present(self) -> bool:
        t = self.m.time_s()
        if self.fault in ("imu-nack",):
            return False
        if self.fault == "imu-unplugged" and t >= self.unplug_s:
            return False
        return True

    def period(self) -> float:
        ccr = self.reg("CCR")
        pclk = self.rcc.pclk1()
        c = max(ccr & 0xFFF, 1)
        if ccr & (1 << 15):
            return (25 if ccr & (1 << 14) else 3) * c / pclk
        return 2 * c / pclk

    def busy(self) -> bool:
        """A change of the bus is due: short chunks, so the flags come on time."""
        return bool(self.events)

    def next_event(self):
        return self.events[0][0] if self.events else None

    def _at(self, dt: float, action) -> None:
        t = (self.events[-1][0] if self.events else self.m.time_s()) + dt
        self.events.append((t, action))

    def update(self) -> None:
        if not self.events:
            return
        now = self.m.time_s()
        while self.events and self.events[0][0] <= now:
            _t, action = self.events.pop(0)
            action()

    def sr1(self, bits: int, on: bool = True) -> None:
        off = self._off("SR1")
        self.regs[off] = (self.regs[off] | bits) if on else (self.regs[off] & ~bits)

    def sr2(self, bits: int, on: bool = True) -> None:
        off = self._off("SR2")
        self.regs[off] = (self.regs[off] | bits) if on else (self.regs[off] & ~bits)

    def _check_setup(self) -> None:
        log = self.m.log
        pclk1 = self.rcc.pclk1()
        freq = self.reg("CR2") & 0x3F
        mhz = pclk1 / 1e6
        top = self.rcc.lim.apb1_max / 1e6
        ccr = self.reg("CCR")
        fast = bool(ccr & (1 << 15))
        if abs(freq - mhz) > 0.5 or not (4 if fast else 2) <= freq <= top:
            log.flag("i2c.freq", f"CR2.FREQ {freq} with APB1 at {mhz:g} MHz")
        c = ccr & 0xFFF
        thigh, tlow = (c / pclk1, 2 * c / pclk1) if not ccr & (1 << 14) else (
            9 * c / pclk1, 16 * c / pclk1)
        f = 1.0 / (thigh + tlow)
        if fast and (c < 1 or f > 400e3 * 1.001 or tlow < 1.3e-6 or thigh < 0.6e-6):
            log.flag("i2c.scl", f"CCR 0x{ccr:x}: SCL {f / 1e3:.1f} kHz, tLOW "
                     f"{tlow * 1e6:.2f} us, tHIGH {thigh * 1e6:.2f} us")
        trise = self.reg("TRISE") & 0x3F
        want = int(300e-9 * freq * 1e6 + 1e-9) + 1 if fast else freq + 1
        if trise != want:
            log.flag("i2c.trise", f"TRISE {trise} for FREQ {freq} (wants {want})")
        for sig in ("I2C1_SCL", "I2C1_SDA"):
            pins = self.gpio.pins_for(sig)
            if not pins:
                log.flag("gpio.af", f"{sig} is on no pin")
            for p in pins:
                if not self.gpio.open_drain(p):
                    log.flag("gpio.i2c_open_drain", f"{sig} on {p} is push-pull")

    # --- the master's actions ---------------------------------------------------------------
    def _start(self) -> None:
        self.check_last_read()
        if self.fault == "sda-stuck":
            return  # the line is never free: no START (SB never sets)
        if not self.master:
            self._check_setup()
        if self.tx is not None:
            self._finish(True)
        self.rx_wait = None
        self.sr1(SR1_BTF | SR1_TXE | SR1_RXNE, False)

        def done():
            self.master = True
            self.sr2(SR2_MSL | SR2_BUSY)
            self.sr1(SR1_SB)
            off = self._off("CR1")
            self.regs[off] &= ~CR1_START
        self._at(self.period(), done)

    def _stop(self) -> None:
        def done():
            if self.rx and self.tx is not None and self.acked_last:
                self.m.log.flag("i2c.last_byte_nack", f"the read of 0x{self.tx['reg']:02x} "
                                f"ended with an ACKed byte ({len(self.tx['data'])} read)")
            self.master = False
            self.stop_pending = False
            self.sr2(SR2_MSL | SR2_BUSY | SR2_TRA, False)
            off = self._off("CR1")
            self.regs[off] &= ~CR1_STOP
            self._finish(False)
        self._at(self.period(), done)

    def _finish(self, repeated: bool) -> None:
        if self.tx is not None:
            self.tx["end"] = self.m.time_s()
            self.tx["repeated"] = repeated
            self.log.append(self.tx)
            if self.tx["read"]:
                self.last_rx = self.tx
        self.tx = None

    def check_last_read(self) -> None:
        """A read that clocked more bytes than the software took from DR: its last wanted byte
        was ACKed (ACK cleared after EV7_1's deadline), so the slave sent another."""
        t, self.last_rx = self.last_rx, None
        if t is not None and len(t["data"]) > t["cpu"]:
            self.m.log.flag("i2c.last_byte_nack", f"a read clocked {len(t['data'])} bytes, the "
                            f"software took {t['cpu']}: the ACK was cleared too late")

    def _address(self, byte: int) -> None:
        read = bool(byte & 1)
        self.sr1(SR1_SB, False)
        prev = self.log[-1] if self.log and self.log[-1].get("repeated") else None
        self.tx = {"t": self.m.time_s(), "frame": self.m.frame_now(), "addr": byte >> 1,
                   "read": read, "data": [], "cpu": 0,
                   "acked": False, "reg": prev["data"][0] if read and prev and prev["data"]
                   else None}

        def done():
            ok = (byte >> 1) == ADDRESS and self.present()
            self.tx["acked"] = ok
            if not ok:
                self.sr1(SR1_AF)
                return
            self.mpu.begin(self.m.time_s(), read)
            self.rx = read
            self.sr2(SR2_TRA, not read)
            self.sr1(SR1_ADDR)
        self._at(9 * self.period(), done)

    def _addr_cleared(self) -> None:
        self.sr1(SR1_ADDR, False)
        if self.rx:
            self._receive_next()
        else:
            self.sr1(SR1_TXE)

    def _send(self, byte: int) -> None:
        self.sr1(SR1_BTF, False)
        if self.shift_busy:
            self.dr_full = True
            self.pending_byte = byte
            self.sr1(SR1_TXE, False)
            return
        self._shift_out(byte)

    def _shift_out(self, byte: int) -> None:
        self.shift_busy = True
        self.sr1(SR1_TXE)  # DR moved to the shift register at once

        def done():
            self.shift_busy = False
            if not self.present():
                self.sr1(SR1_AF)
                return
            self.mpu.write_byte(byte)
            if self.tx is not None:
                self.tx["data"].append(byte)
            if self.dr_full:
                self.dr_full = False
                self._shift_out(self.pending_byte)
            else:
                self.sr1(SR1_BTF | SR1_TXE)
                if self.stop_pending:
                    self._stop()
        self._at(9 * self.period(), done)

    def _receive_next(self) -> None:
        def done():
            ack = bool(self.reg("CR1") & CR1_ACK)
            b = self.mpu.read_byte() if self.present() else 0xFF
            self.acked_last = ack
            self.bytes_rx += 1
            if self.tx is not None:
                self.tx["data"].append(b)
            if self.reg("SR1") & SR1_RXNE:
                self.rx_wait = (b, ack)  # SCL held low until DR is read
                self.sr1(SR1_BTF)
                return
            self._to_dr(b, ack)
        self._at(9 * self.period(), done)

    def _to_dr(self, b: int, ack: bool) -> None:
        off = self._off("DR")
        self.regs[off] = b
        self.sr1(SR1_RXNE)
        if self.stop_pending:
            self._stop()
        elif ack:
            self._receive_next()

    # --- registers --------------------------------------------------------------------------
    def read(self, r, off):
        self.update()
        name = r.name
        if name == "SR1":
            self.sr1_read = True
            return self.regs[off]
        if name == "SR2":
            v = self.regs[off]
            if self.fault == "sda-stuck" and self.reg("CR1") & CR1_PE:
                v |= SR2_BUSY
            if self.sr1_read and self.reg("SR1") & SR1_ADDR:
                self._addr_cleared()
            self.sr1_read = False
            return v
        if name == "DR":
            v = self.regs[off]
            if self.reg("SR1") & SR1_RXNE:
                t = self.tx if self.tx is not None and self.tx["read"] else self.last_rx
                if t is not None:
                    t["cpu"] += 1
            self.sr1(SR1_RXNE, False)
            if self.rx_wait is not None:
                b, ack = self.rx_wait
                self.rx_wait = None
                self.sr1(SR1_BTF, False)
                self._to_dr(b, ack)
            return v
        return self.regs[off]

    def write(self, r, off, value):
        self.update()
        name = r.name
        if name == "CR1":
            old = self.regs[off]
            if value & CR1_SWRST:
                for o, reg in self.p.registers.items():
                    self.regs[o] = reg.reset
                self.regs[off] = value
                self.events.clear()
                self.master = self.shift_busy = self.dr_full = False
                self.rx_wait, self.tx, self.stop_pending = None, None, False
                return
            self.regs[off] = value
            if not value & CR1_PE:
                self.set("SR1", 0)
                self.set("SR2", 0)
                self.master = False
                self.events.clear()
                return
            if value & CR1_START and not old & CR1_START:
                self._start()
            if value & CR1_STOP and not old & CR1_STOP:
                if self.master and not self.events and not self.shift_busy:
                    self._stop()
                elif self.master:
                    self.stop_pending = True
                else:
                    self.regs[off] &= ~CR1_STOP
            return
        if name in ("CCR", "TRISE"):
            if self.reg("CR1") & CR1_PE:
                self.m.log.flag("i2c.config_pe", f"{name} = 0x{value:x} while PE = 1")
            self.regs[off] = value
            return
        if name == "SR1":  # rc_w0: writing 0 clears the error flags
            self.regs[off] &= value | 0xFF
            return
        if name == "DR":
            self.regs[off] = value & 0xFF
            sr1 = self.reg("SR1")
            if sr1 & SR1_SB:
                self._address(value & 0xFF)
            elif self.master and not self.rx and not sr1 & SR1_ADDR:
                self._send(value & 0xFF)
            else:
                self.m.log.flag("i2c.sequence", f"DR = 0x{value:02x} with SR1 0x{sr1:x}")
            return
        self.regs[off] = value
