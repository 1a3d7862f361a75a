/* qemu-f405 start-up: the common STM32F4 one with the chip's vector table size. STM32F405: 82 interrupt lines (RM0090) */
#define FW_IRQ_COUNT 82
#include "../common/startup_stm32f4.c"
