"""`taichi-pbf firmware emulate DIR`: the board image (fluid.elf, as linked) run instruction by
instruction by unicorn on models of the STM32F401 / STM32F411 written from the vendor's
documents, not from the drivers: register truth from ST's SVD, behaviour from RM0368 /
RM0383, an MPU-6050 on I2C1 and a WS2812B strip on SPI1's MOSI. One job per module:

- `svd`: where ST's SVD files come from (pinned by sha256), and a reader;
- `memmap`: the memory map and the check of every peripheral access (address, width, access
  type, reserved bits, RCC clock gate);
- `cpu`: the Cortex-M4 harness (unicorn, SysTick, exception entry and return, WFI, NVIC/SCB);
- `rcc`: RCC, FLASH and PWR (the clock tree and its limits, wait states, VOS);
- `gpio`: the ports and the alternate-function table;
- `i2c`: I2C1 as master, and the MPU-6050;
- `spidma`: SPI1 and DMA2 (request routes, stream rules);
- `ws2812`: the strip's decoder with the datasheet's tolerances;
- `rules`: the rules, each citing its section, and the log of violations;
- `machine`: the board (the models wired together) and its run loop;
- `runner`: a run of a folder's image, the comparisons and emulate.md / emulate.json.

docs/emulator.md says what is modelled, how, and what is not."""
