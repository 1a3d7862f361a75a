/* The STM32F4 registers the firmware uses (RM0368 for the F401, RM0383 for the F411, RM0090
 * for the F405; the same addresses and bits on all three for these blocks). */
#ifndef FW_STM32F4_H
#define FW_STM32F4_H

/* Reset and clock control. */
#define RCC_BASE 0x40023800u
#define RCC_CR (RCC_BASE + 0x00u)
#define RCC_CR_HSION (1u << 0)
#define RCC_CR_HSIRDY (1u << 1)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_PLLCFGR (RCC_BASE + 0x04u)
#define RCC_PLLCFGR_SRC_HSE (1u << 22)
/* PLLM 0-5, PLLN 6-14, PLLP 16-17, PLLSRC 22, PLLQ 24-27; the other bits are reserved. */
#define RCC_PLLCFGR_FIELDS 0x0F437FFFu
#define RCC_CFGR (RCC_BASE + 0x08u)
#define RCC_CFGR_SW_MASK 0x3u
#define RCC_CFGR_SW_HSI 0x0u
#define RCC_CFGR_SW_PLL 0x2u
#define RCC_CFGR_SWS_MASK (0x3u << 2)
#define RCC_CFGR_SWS_PLL (0x2u << 2)
#define RCC_AHB1ENR (RCC_BASE + 0x30u)
#define RCC_AHB1ENR_GPIOA (1u << 0)
#define RCC_AHB1ENR_GPIOB (1u << 1)
#define RCC_AHB1ENR_DMA2 (1u << 22)
#define RCC_APB1ENR (RCC_BASE + 0x40u)
#define RCC_APB1ENR_I2C1 (1u << 21)
#define RCC_APB1ENR_PWR (1u << 28)
#define RCC_APB1RSTR (RCC_BASE + 0x20u)
#define RCC_APB2ENR (RCC_BASE + 0x44u)
#define RCC_APB2ENR_USART1 (1u << 4)
#define RCC_APB2ENR_SPI1 (1u << 12)

#define PWR_CR 0x40007000u
#define PWR_CR_VOS_SHIFT 14

#define FLASH_ACR 0x40023C00u
#define FLASH_ACR_PRFTEN (1u << 8)
#define FLASH_ACR_ICEN (1u << 9)
#define FLASH_ACR_DCEN (1u << 10)

/* GPIO ports A..I, 0x400 apart. */
#define GPIO_BASE(port) (0x40020000u + 0x400u * (uint32_t)(port))
#define GPIO_MODER(port) (GPIO_BASE(port) + 0x00u)
#define GPIO_OTYPER(port) (GPIO_BASE(port) + 0x04u)
#define GPIO_OSPEEDR(port) (GPIO_BASE(port) + 0x08u)
#define GPIO_PUPDR(port) (GPIO_BASE(port) + 0x0Cu)
#define GPIO_BSRR(port) (GPIO_BASE(port) + 0x18u)
#define GPIO_AFRL(port) (GPIO_BASE(port) + 0x20u)
#define GPIO_AFRH(port) (GPIO_BASE(port) + 0x24u)

/* I2C1. */
#define I2C1_BASE 0x40005400u
#define I2C_CR1 (I2C1_BASE + 0x00u)
#define I2C_CR1_PE (1u << 0)
#define I2C_CR1_START (1u << 8)
#define I2C_CR1_STOP (1u << 9)
#define I2C_CR1_ACK (1u << 10)
#define I2C_CR1_SWRST (1u << 15)
#define I2C_CR2 (I2C1_BASE + 0x04u)
#define I2C_DR (I2C1_BASE + 0x10u)
#define I2C_SR1 (I2C1_BASE + 0x14u)
#define I2C_SR1_SB (1u << 0)
#define I2C_SR1_ADDR (1u << 1)
#define I2C_SR1_BTF (1u << 2)
#define I2C_SR1_RXNE (1u << 6)
#define I2C_SR1_TXE (1u << 7)
#define I2C_SR1_BERR (1u << 8)
#define I2C_SR1_ARLO (1u << 9)
#define I2C_SR1_AF (1u << 10)
#define I2C_SR2 (I2C1_BASE + 0x18u)
#define I2C_SR2_BUSY (1u << 1)
#define I2C_CCR (I2C1_BASE + 0x1Cu)
#define I2C_CCR_FS (1u << 15)
#define I2C_TRISE (I2C1_BASE + 0x20u)

/* SPI1. */
#define SPI1_BASE 0x40013000u
#define SPI_CR1 (SPI1_BASE + 0x00u)
#define SPI_CR1_MSTR (1u << 2)
#define SPI_CR1_BR_SHIFT 3
#define SPI_CR1_SPE (1u << 6)
#define SPI_CR1_SSI (1u << 8)
#define SPI_CR1_SSM (1u << 9)
#define SPI_CR1_BIDIOE (1u << 14)
#define SPI_CR1_BIDIMODE (1u << 15)
#define SPI_CR2 (SPI1_BASE + 0x04u)
#define SPI_CR2_TXDMAEN (1u << 1)
#define SPI_SR (SPI1_BASE + 0x08u)
#define SPI_SR_TXE (1u << 1)
#define SPI_SR_BSY (1u << 7)
#define SPI_DR (SPI1_BASE + 0x0Cu)

/* DMA2, stream s. */
#define DMA2_BASE 0x40026400u
#define DMA_LISR (DMA2_BASE + 0x00u)
#define DMA_HISR (DMA2_BASE + 0x04u)
#define DMA_LIFCR (DMA2_BASE + 0x08u)
#define DMA_HIFCR (DMA2_BASE + 0x0Cu)
#define DMA_SCR(s) (DMA2_BASE + 0x10u + 0x18u * (uint32_t)(s))
#define DMA_SNDTR(s) (DMA2_BASE + 0x14u + 0x18u * (uint32_t)(s))
#define DMA_SPAR(s) (DMA2_BASE + 0x18u + 0x18u * (uint32_t)(s))
#define DMA_SM0AR(s) (DMA2_BASE + 0x1Cu + 0x18u * (uint32_t)(s))
#define DMA_SFCR(s) (DMA2_BASE + 0x24u + 0x18u * (uint32_t)(s))
#define DMA_SCR_EN (1u << 0)
#define DMA_SCR_DIR_M2P (1u << 6)
#define DMA_SCR_MINC (1u << 10)
#define DMA_SCR_CHSEL_SHIFT 25

/* USART1 (APB2). */
#define USART1_BASE 0x40011000u
#define USART_SR (USART1_BASE + 0x00u)
#define USART_SR_TC (1u << 6)
#define USART_SR_TXE (1u << 7)
#define USART_DR (USART1_BASE + 0x04u)
#define USART_BRR (USART1_BASE + 0x08u)
#define USART_CR1 (USART1_BASE + 0x0Cu)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_UE (1u << 13)

/* Cortex-M4 core. */
#define SCB_CPACR 0xE000ED88u
#define SYST_CSR 0xE000E010u
#define SYST_RVR 0xE000E014u
#define SYST_CVR 0xE000E018u
#define SYST_CSR_ENABLE (1u << 0)
#define SYST_CSR_TICKINT (1u << 1)
#define SYST_CSR_CLKSOURCE (1u << 2)
#define SYST_CSR_COUNTFLAG (1u << 16)

#endif
