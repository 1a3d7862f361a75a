/* blackpill-f401 start-up: the common STM32F4 one with the chip's vector table size. STM32F401: 85 interrupt lines (RM0368) */
#define FW_IRQ_COUNT 85
#include "../common/startup_stm32f4.c"
