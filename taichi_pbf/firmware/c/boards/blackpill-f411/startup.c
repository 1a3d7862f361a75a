/* blackpill-f411 start-up: the common STM32F4 one with the chip's vector table size. STM32F411: 86 interrupt lines (RM0383) */
#define FW_IRQ_COUNT 86
#include "../common/startup_stm32f4.c"
