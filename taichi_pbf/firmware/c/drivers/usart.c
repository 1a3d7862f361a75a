#include "usart.h"

#include "hw.h"
#include "stm32f4.h"

#define USART_SPINS 100000u /* far more than one byte at 115200 baud at 100 MHz */

void usart_init(uint32_t pclk2_hz, uint32_t baud)
{
    REG_SET(RCC_AHB1ENR, RCC_AHB1ENR_GPIOA);
    REG_SET(RCC_APB2ENR, RCC_APB2ENR_USART1);
    /* PA9: alternate function 7 (USART1_TX). */
    REG_WR(GPIO_MODER(0), (REG_RD(GPIO_MODER(0)) & ~(3u << 18)) | (2u << 18));
    REG_WR(GPIO_AFRH(0), (REG_RD(GPIO_AFRH(0)) & ~(0xFu << 4)) | (7u << 4));
    REG_WR(USART_BRR, (pclk2_hz + baud / 2u) / baud);
    REG_WR(USART_CR1, USART_CR1_UE | USART_CR1_TE);
}

int usart_write(const void *data, int n)
{
    const uint8_t *p = (const uint8_t *)data;
    for (int k = 0; k < n; k++) {
        if (!hw_wait_set(USART_SR, USART_SR_TXE, USART_SPINS))
            return k;
        REG_WR(USART_DR, p[k]);
    }
    return n;
}
