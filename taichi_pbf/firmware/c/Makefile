# A complete firmware for one taichi-pbf config and one board (board.mk names it).
#   make               fluid.elf and fluid.bin for the board (the main loop, drivers, solver, LEDs)
#   make flash         write fluid.bin through the ROM's USB DFU loader (hold BOOT0, plug in)
#   make flash-stlink  write fluid.bin with an ST-Link (st-flash)
#   make test          host (cc): the golden test against the Taichi run, then the driver tests
#                      against register fakes (MPU-6050, NACK/timeout, WS2812 bits, frame rule)
#   make board-test    the board image in QEMU (netduinoplus2): the IMU times out for real, the
#                      wire bytes go out on USART1 into board-test/wire.bin and are compared with
#                      a taichi-pbf run of the config under its constant gravity
#   make arm           the golden test image for the emulator; flash and RAM
#   make emulate       the golden test inside QEMU with semihosting; instructions per step
#   make bench         instructions per step for iterations 1-4 under QEMU
#   make size          flash and RAM of the board image (and of the solver and LED stage)
#   make warnings      every C file with -Werror, for the host (what is portable) and the board
# -ffp-contract=off everywhere: no fused multiply-adds, so host and target round alike.

include board.mk

CC ?= cc
ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
ARM_OBJCOPY ?= arm-none-eabi-objcopy
QEMU ?= qemu-system-arm
DFU_UTIL ?= dfu-util
ST_FLASH ?= st-flash

INC = -I. -Isolver -Iled -Idrivers -Iapp -Itest
# EXTRA_CFLAGS: say -DPBF_NB_POOL=4000 (see solver/pbf.c).
CSTD = -std=c99 -ffp-contract=off -fno-math-errno -Wall -Wextra -Werror $(INC) $(EXTRA_CFLAGS)
HOST_CFLAGS = $(CSTD) -O2
ARM_ARCH = -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
# -O3 -funroll-loops: the pair, LED and SPI-encoding loops share their count, compare and
# branch among a few rounds (2026-12-25, configs/patch_256.yaml's worst case: 2.4% fewer
# instructions a frame than -O2); the same arithmetic in the same order, so the same bits.
ARM_CFLAGS = $(CSTD) -O3 -funroll-loops $(ARM_ARCH) -ffunction-sections -fdata-sections
# The test images (golden, bench) use newlib's semihosting start-up on the emulator's map.
SEMI_LDFLAGS = $(ARM_ARCH) --specs=rdimon.specs -T boards/qemu-f405/memory.ld -Wl,--gc-sections
# The board image has its own start-up: no newlib start-up, no heap, no semihosting.
BOARD_LDFLAGS = $(ARM_ARCH) -nostartfiles --specs=nano.specs --specs=nosys.specs \
	-T boards/$(BOARD)/memory.ld -Wl,--gc-sections -Wl,-Map=build/$(BOARD).map
# A run that never ends (a hang in the firmware) is stopped: the emulator exits by semihosting.
QEMU_RUN = timeout 120 $(QEMU)
QEMU_FLAGS = -M netduinoplus2 -nographic -semihosting-config enable=on,target=native \
	-icount shift=0

SOLVER = solver/pbf.c led/led.c
HEADERS = fluid_config.h board.h solver/pbf.h led/led.h test/cycles.h
DRIVERS = drivers/clock.c drivers/i2c.c drivers/mpu6050.c drivers/ws2812.c drivers/usart.c
DRIVER_HEADERS = drivers/hw.h drivers/stm32f4.h drivers/clock.h drivers/i2c.h drivers/mpu6050.h \
	drivers/ws2812.h drivers/usart.h app/frame.h
APP = app/main.c app/frame.c
BOARD_SRC = $(APP) $(DRIVERS) $(SOLVER) boards/$(BOARD)/startup.c
BOARD_DEPS = $(BOARD_SRC) $(HEADERS) $(DRIVER_HEADERS) boards/common/startup_stm32f4.c \
	boards/$(BOARD)/memory.ld

.PHONY: all flash flash-stlink test board-test arm size objects emulate bench warnings example \
	clean

all: fluid.elf fluid.bin

fluid.elf: $(BOARD_DEPS)
	@mkdir -p build
	$(ARM_CC) $(ARM_CFLAGS) $(BOARD_LDFLAGS) -o $@ $(BOARD_SRC) -lm

fluid.bin: fluid.elf
	$(ARM_OBJCOPY) -O binary $< $@

# The README's example (app/example.c) for the board.
EXAMPLE_SRC = app/example.c app/frame.c drivers/clock.c drivers/i2c.c drivers/mpu6050.c \
	drivers/ws2812.c $(SOLVER) boards/$(BOARD)/startup.c
example: build/example.elf
build/example.elf: $(EXAMPLE_SRC) $(HEADERS) $(DRIVER_HEADERS) boards/$(BOARD)/memory.ld
	@mkdir -p build
	$(ARM_CC) $(ARM_CFLAGS) $(BOARD_LDFLAGS) -o $@ $(EXAMPLE_SRC) -lm

flash: fluid.bin
	$(DFU_UTIL) -a 0 -s $(FLASH_ORIGIN):leave -D fluid.bin

flash-stlink: fluid.bin
	$(ST_FLASH) write fluid.bin $(FLASH_ORIGIN)

# --- host tests -------------------------------------------------------------------------------

test: build/golden_host build/driver_test
	./build/golden_host
	./build/driver_test

build/golden_host: test/golden_test.c test/cycles_host.c $(SOLVER) $(HEADERS) golden.h
	@mkdir -p build
	$(CC) $(HOST_CFLAGS) -DLED_DIAGNOSTICS -o $@ test/golden_test.c test/cycles_host.c $(SOLVER) -lm

# The drivers and the frame logic against register fakes (test/fake_regs.c).
FAKED = drivers/clock.c drivers/i2c.c drivers/mpu6050.c drivers/ws2812.c
build/driver_test: test/driver_test.c test/fake_regs.c test/fake_regs.h app/frame.c $(FAKED) \
		solver/pbf.c $(HEADERS) $(DRIVER_HEADERS) golden.h
	@mkdir -p build
	$(CC) $(HOST_CFLAGS) -DFW_FAKE_REGS -o $@ test/driver_test.c test/fake_regs.c app/frame.c \
		$(FAKED) solver/pbf.c -lm

# --- the board image in the emulator ------------------------------------------------------------

build/board_test.elf: $(BOARD_DEPS)
	@mkdir -p build
	$(ARM_CC) $(ARM_CFLAGS) -DFW_BOARD_TEST $(BOARD_LDFLAGS) -o $@ $(BOARD_SRC) -lm

build/board_compare: test/board_compare.c $(SOLVER) $(HEADERS) board_expect.h
	@mkdir -p build
	$(CC) $(HOST_CFLAGS) -DLED_DIAGNOSTICS -o $@ test/board_compare.c $(SOLVER) -lm

board-test: build/board_test.elf build/board_compare
	@mkdir -p board-test
	@rm -f board-test/wire.bin
	$(QEMU_RUN) $(QEMU_FLAGS) -serial file:board-test/wire.bin -kernel build/board_test.elf \
		> board-test/qemu.log
	./build/board_compare board-test/wire.bin

# --- the golden test and the bench in the emulator ----------------------------------------------

build/%.o: %.c $(HEADERS) $(DRIVER_HEADERS) golden.h
	@mkdir -p $(dir $@)
	$(ARM_CC) $(ARM_CFLAGS) -c -o $@ $<

# The golden test's LED stage keeps what it needs to explain a differing byte (led/led.h); the
# sizes and the bench use the plain one.
build/led/led_diag.o: led/led.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(ARM_CC) $(ARM_CFLAGS) -DLED_DIAGNOSTICS -c -o $@ led/led.c

build/test/golden_test.o: test/golden_test.c $(HEADERS) golden.h
	@mkdir -p $(dir $@)
	$(ARM_CC) $(ARM_CFLAGS) -DLED_DIAGNOSTICS -c -o $@ test/golden_test.c

build/golden.elf: build/test/golden_test.o build/test/startup_semihost.o build/solver/pbf.o \
		build/led/led_diag.o
	$(ARM_CC) $(SEMI_LDFLAGS) -o $@ $^ -lm

build/bench.elf: build/test/bench.o build/test/startup_semihost.o build/solver/pbf.o \
		build/led/led.o build/drivers/ws2812.o
	$(ARM_CC) $(SEMI_LDFLAGS) -o $@ $^ -lm

# Flash = code + constants + initial data; RAM = data + bss (+ the stack the board reserves).
SIZES = awk ' \
	  /:$$/ { f = $$1 } \
	  $$1 ~ /^\.(text|rodata|isr_vector|ARM\.ex|init_array|fini_array|preinit_array)/ { fl[f] += $$2 } \
	  $$1 ~ /^\.data/ { fl[f] += $$2; ram[f] += $$2 } \
	  $$1 ~ /^\.(bss|stack)/ { ram[f] += $$2 } \
	  END { for (k in fl) if (k ~ /pbf\.o|led\.o/) { sf += fl[k]; sr += ram[k] } \
	        printf "solver + LED stage (pbf.o, led.o): flash %d bytes, RAM %d bytes\n", sf, sr; \
	        for (k in fl) { \
	          if (k ~ /golden\.elf/) \
	            printf "golden test image (build/golden.elf, with newlib and golden.h): flash %d bytes, RAM %d bytes\n", fl[k], ram[k]; \
	          if (k ~ /fluid\.elf/) \
	            printf "board image (fluid.elf, $(BOARD)): flash %d bytes, RAM %d bytes (stack included)\n", fl[k], ram[k] } }'

arm: build/golden.elf build/led/led.o
	@$(ARM_SIZE) -A build/solver/pbf.o build/led/led.o build/golden.elf | $(SIZES)

size: build/solver/pbf.o build/led/led.o fluid.elf
	@$(ARM_SIZE) -A build/solver/pbf.o build/led/led.o fluid.elf | $(SIZES)

objects: build/solver/pbf.o build/led/led.o
	@$(ARM_SIZE) -A build/solver/pbf.o build/led/led.o | $(SIZES)

emulate: build/golden.elf
	$(QEMU_RUN) $(QEMU_FLAGS) -kernel build/golden.elf | tee build/emulate.log
	@grep -q '^golden: PASS' build/emulate.log

bench: build/bench.elf
	$(QEMU_RUN) $(QEMU_FLAGS) -kernel build/bench.elf

# Every C file: the portable ones for the host too (the drivers against the register fakes),
# the board's start-up and main loop for the board only (they are the hardware).
warnings: golden.h board_expect.h
	@mkdir -p build/warn
	for f in $(SOLVER) app/frame.c test/golden_test.c test/cycles_host.c test/board_compare.c; do \
	  $(CC) $(HOST_CFLAGS) -DLED_DIAGNOSTICS -c -o build/warn/host.o $$f || exit 1; done
	for f in $(FAKED) test/driver_test.c test/fake_regs.c; do \
	  $(CC) $(HOST_CFLAGS) -DFW_FAKE_REGS -c -o build/warn/host.o $$f || exit 1; done
	for f in $(BOARD_SRC) app/example.c; do \
	  $(ARM_CC) $(ARM_CFLAGS) -c -o build/warn/arm.o $$f || exit 1; \
	  $(ARM_CC) $(ARM_CFLAGS) -DFW_BOARD_TEST -c -o build/warn/arm.o $$f || exit 1; done
	for f in test/golden_test.c test/bench.c test/startup_semihost.c led/led.c; do \
	  $(ARM_CC) $(ARM_CFLAGS) -DLED_DIAGNOSTICS -c -o build/warn/arm.o $$f || exit 1; done
	@echo "warnings: every C file builds with -std=c99 -Wall -Wextra -Werror"

clean:
	rm -rf build board-test fluid.elf fluid.bin
