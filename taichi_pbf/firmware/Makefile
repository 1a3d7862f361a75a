# The C solver and LED stage for one taichi-pbf config (fluid_config.h, golden.h).
#   make test      host build (cc) of the golden test against the Taichi run
#   make arm       Cortex-M4F build (arm-none-eabi-gcc, newlib); prints flash and RAM
#   make emulate   the golden test inside QEMU's netduinoplus2 (STM32F405) with semihosting;
#                  counts instructions per step and per frame
#   make bench     instructions per step for iterations 1-4 under QEMU (scene of fluid_config.h)
#   make size      flash and RAM of the solver and LED stage alone
# -ffp-contract=off everywhere: no fused multiply-adds, so host and target round alike.

CC ?= cc
ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
QEMU ?= qemu-system-arm

# EXTRA_CFLAGS: say -DPBF_NB_POOL=4000 (see pbf.c).
CSTD = -std=c99 -ffp-contract=off -Wall -Wextra $(EXTRA_CFLAGS)
HOST_CFLAGS = $(CSTD) -O2
ARM_ARCH = -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
ARM_CFLAGS = $(CSTD) -O2 $(ARM_ARCH) -ffunction-sections -fdata-sections
ARM_LDFLAGS = $(ARM_ARCH) --specs=rdimon.specs -T stm32f405.ld -Wl,--gc-sections
QEMU_FLAGS = -M netduinoplus2 -nographic -semihosting-config enable=on,target=native \
	-icount shift=0

SOLVER = pbf.c led.c
HEADERS = pbf.h led.h clock.h fluid_config.h

.PHONY: test arm size emulate bench clean

test: build/golden_host
	./build/golden_host

build/golden_host: golden_test.c clock_host.c $(SOLVER) $(HEADERS) golden.h
	@mkdir -p build
	$(CC) $(HOST_CFLAGS) -DLED_DIAGNOSTICS -o $@ golden_test.c clock_host.c $(SOLVER) -lm

build/%.o: %.c $(HEADERS) golden.h
	@mkdir -p build
	$(ARM_CC) $(ARM_CFLAGS) -c -o $@ $<

# The golden test's LED stage keeps what it needs to explain a differing byte (led.h); the
# sizes and the bench use the plain one.
build/led_diag.o: led.c $(HEADERS)
	@mkdir -p build
	$(ARM_CC) $(ARM_CFLAGS) -DLED_DIAGNOSTICS -c -o $@ led.c

build/golden_test.o: golden_test.c $(HEADERS) golden.h
	@mkdir -p build
	$(ARM_CC) $(ARM_CFLAGS) -DLED_DIAGNOSTICS -c -o $@ golden_test.c

build/golden.elf: build/golden_test.o build/startup_stm32f405.o build/pbf.o build/led_diag.o stm32f405.ld
	$(ARM_CC) $(ARM_LDFLAGS) -o $@ $(filter %.o,$^) -lm

build/bench.elf: build/bench.o build/startup_stm32f405.o build/pbf.o build/led.o stm32f405.ld
	$(ARM_CC) $(ARM_LDFLAGS) -o $@ $(filter %.o,$^) -lm

# Flash = code + constants + initial data; RAM = data + bss (the stack comes on top).
SIZES = awk ' \
	  /^build.*:/ { f = $$1 } \
	  $$1 ~ /^\.(text|rodata|isr_vector|ARM\.ex|init_array|fini_array|preinit_array)/ { fl[f] += $$2 } \
	  $$1 ~ /^\.data/ { fl[f] += $$2; ram[f] += $$2 } \
	  $$1 ~ /^\.bss/ { ram[f] += $$2 } \
	  END { printf "solver + LED stage (pbf.o, led.o): flash %d bytes, RAM %d bytes\n", \
	          fl["build/pbf.o"] + fl["build/led.o"], ram["build/pbf.o"] + ram["build/led.o"]; \
	        if ("build/golden.elf" in fl) \
	          printf "golden test image (build/golden.elf, with newlib and golden.h): flash %d bytes, RAM %d bytes\n", \
	            fl["build/golden.elf"], ram["build/golden.elf"] }'

arm: build/golden.elf build/led.o
	@$(ARM_SIZE) -A build/pbf.o build/led.o build/golden.elf | $(SIZES)

size: build/pbf.o build/led.o
	@$(ARM_SIZE) -A build/pbf.o build/led.o | $(SIZES)

emulate: build/golden.elf
	$(QEMU) $(QEMU_FLAGS) -kernel build/golden.elf | tee build/emulate.log
	@grep -q '^golden: PASS' build/emulate.log

bench: build/bench.elf
	$(QEMU) $(QEMU_FLAGS) -kernel build/bench.elf

clean:
	rm -rf build
