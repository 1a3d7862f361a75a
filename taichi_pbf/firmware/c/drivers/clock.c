#include "clock.h"

#include "board.h"
#include "hw.h"
#include "stm32f4.h"

fw_clock_info fw_clock = {FW_HSI_HZ, FW_HSI_HZ, FW_HSI_HZ, FW_CLOCK_HSI, FW_CLOCK_OK};

/* Polls of a ready bit before giving up: far longer than the crystal's start-up (2 ms at most
 * by the datasheets) even at the 16 MHz the core runs on meanwhile. */
#define CLOCK_SPINS 200000u

static void use_hsi(int fault)
{
    REG_SET(RCC_CR, RCC_CR_HSION);
    (void)hw_wait_set(RCC_CR, RCC_CR_HSIRDY, CLOCK_SPINS);
    REG_WR(RCC_CFGR, (REG_RD(RCC_CFGR) & ~(RCC_CFGR_SW_MASK | 0xFFF0u)) | RCC_CFGR_SW_HSI);
    REG_CLR(RCC_CR, RCC_CR_PLLON | RCC_CR_HSEON);
    fw_clock.sysclk_hz = fw_clock.pclk1_hz = fw_clock.pclk2_hz = FW_HSI_HZ;
    fw_clock.source = FW_CLOCK_HSI;
    fw_clock.fault = (uint8_t)fault;
}

/* Bus divider codes: AHB 1/2/4/8/16... -> 0, 8, 9, 10, 11...; APB 1/2/4/8/16 -> 0, 4, 5, 6, 7:
 * 0 for no division, else `first` for 2 and one more per further halving. */
static uint32_t divider_code(uint32_t div, uint32_t first)
{
    uint32_t c = 0;
    while (div > 1u) {
        div >>= 1;
        c = c ? c + 1u : first;
    }
    return c;
}

static uint32_t ahb_code(uint32_t div) { return divider_code(div, 8u); }
static uint32_t apb_code(uint32_t div) { return divider_code(div, 4u); }

int fw_clock_start(void)
{
    REG_SET(RCC_APB1ENR, RCC_APB1ENR_PWR);
    REG_WR(PWR_CR, (REG_RD(PWR_CR) & ~(3u << PWR_CR_VOS_SHIFT)) |
                       ((uint32_t)FW_PWR_VOS << PWR_CR_VOS_SHIFT));
    REG_SET(RCC_CR, RCC_CR_HSEON);
    if (!hw_wait_set(RCC_CR, RCC_CR_HSERDY, CLOCK_SPINS)) {
        use_hsi(FW_CLOCK_NO_HSE);
        return fw_clock.fault;
    }
    /* Only the PLL's fields: the reserved bits (bit 29 resets to 1) keep their reset value
     * (RM0368 §6.3.2 and §1.2). */
    REG_WR(RCC_PLLCFGR, (REG_RD(RCC_PLLCFGR) & ~RCC_PLLCFGR_FIELDS) | (uint32_t)FW_PLLM |
                            ((uint32_t)FW_PLLN << 6) | ((uint32_t)(FW_PLLP / 2 - 1) << 16) |
                            RCC_PLLCFGR_SRC_HSE | ((uint32_t)FW_PLLQ << 24));
    REG_SET(RCC_CR, RCC_CR_PLLON);
    if (!hw_wait_set(RCC_CR, RCC_CR_PLLRDY, CLOCK_SPINS)) {
        use_hsi(FW_CLOCK_NO_PLL);
        return fw_clock.fault;
    }
    /* More wait states before the faster clock, then the dividers, then the switch. */
    REG_WR(FLASH_ACR, (uint32_t)FW_FLASH_LATENCY | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN |
                          FLASH_ACR_DCEN);
    REG_WR(RCC_CFGR, (ahb_code(FW_AHB_DIV) << 4) | (apb_code(FW_APB1_DIV) << 10) |
                         (apb_code(FW_APB2_DIV) << 13));
    REG_WR(RCC_CFGR, (REG_RD(RCC_CFGR) & ~RCC_CFGR_SW_MASK) | RCC_CFGR_SW_PLL);
    uint32_t spins = CLOCK_SPINS;
    while ((REG_RD(RCC_CFGR) & RCC_CFGR_SWS_MASK) != RCC_CFGR_SWS_PLL && --spins) {
    }
    if (!spins) {
        REG_WR(FLASH_ACR, (uint32_t)FW_FLASH_LATENCY | FLASH_ACR_ICEN | FLASH_ACR_DCEN);
        use_hsi(FW_CLOCK_NO_SWITCH);
        return fw_clock.fault;
    }
    fw_clock.sysclk_hz = FW_SYSCLK_HZ;
    fw_clock.pclk1_hz = FW_SYSCLK_HZ / FW_AHB_DIV / FW_APB1_DIV;
    fw_clock.pclk2_hz = FW_SYSCLK_HZ / FW_AHB_DIV / FW_APB2_DIV;
    fw_clock.source = FW_CLOCK_PLL;
    fw_clock.fault = FW_CLOCK_OK;
    return FW_CLOCK_OK;
}
