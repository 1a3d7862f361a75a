#include "ws2812.h"

#include "hw.h"
#include "stm32f4.h"

#if FW_WS_BITS > 8 || FW_WS_HIGH1 >= FW_WS_BITS || FW_WS_HIGH0 >= FW_WS_HIGH1
#error "board.h: WS2812 encoding out of range"
#endif
#if FW_WS_HSI_BITS > 8 || FW_WS_HSI_HIGH1 >= FW_WS_HSI_BITS || FW_WS_HSI_HIGH0 >= FW_WS_HSI_HIGH1
#error "board.h: WS2812 HSI encoding out of range"
#endif

/* The encoding in use: SPI prescaler code, SPI bits an LED bit, high bits of a 0 and a 1,
 * zero bytes of the reset gap. */
typedef struct {
    uint32_t br, bits, high0, high1, reset_bytes;
} ws_mode;

static const ws_mode mode_pll = {FW_WS_SPI_BR, FW_WS_BITS, FW_WS_HIGH0, FW_WS_HIGH1,
                                 FW_WS_RESET_BYTES};
static const ws_mode mode_hsi = {FW_WS_HSI_SPI_BR, FW_WS_HSI_BITS, FW_WS_HSI_HIGH0,
                                 FW_WS_HSI_HIGH1, FW_WS_HSI_RESET_BYTES};
static const ws_mode *mode = &mode_pll;

/* Four LED bits (a nibble, most significant first) as 4 * bits SPI bits. */
static uint32_t nibble[16];
static int nibble_ready;
static uint8_t frame_buf[WS_FRAME_BYTES_MAX];
static uint32_t ws_spins = 100000u;

static void make_nibbles(void)
{
    const uint32_t one = ((1u << mode->high1) - 1u) << (mode->bits - mode->high1);
    const uint32_t zero = ((1u << mode->high0) - 1u) << (mode->bits - mode->high0);
    for (uint32_t v = 0; v < 16u; v++) {
        uint32_t p = 0;
        for (int b = 3; b >= 0; b--)
            p = (p << mode->bits) | (((v >> b) & 1u) ? one : zero);
        nibble[v] = p;
    }
    nibble_ready = 1;
}

int ws2812_clock(uint32_t pclk2_hz)
{
    const ws_mode *want = pclk2_hz == FW_APB2_HZ ? &mode_pll
                          : pclk2_hz == FW_HSI_HZ ? &mode_hsi : (const ws_mode *)0;
    mode = want ? want : &mode_pll;
    nibble_ready = 0;
    return want ? 0 : -1;
}

int ws2812_encode(const uint8_t *wire, int n, uint8_t *out)
{
    int w = 0;
    if (!nibble_ready)
        make_nibbles();
    const int nbits = 4 * (int)mode->bits;
    for (int k = 0; k < FW_WS_LEAD_BYTES; k++)
        out[w++] = 0;
    /* A wire byte is 8 x bits SPI bits, whole bytes: each starts with no bits pending. With at
     * most 4 bits an LED bit (the PLL clock's 3) its two nibbles make one 32-bit word, its
     * bytes written straight out; otherwise a 32-bit accumulator holds the at most 4 bits left
     * over from the first nibble and the second's 4 x bits <= 28 (a 64-bit one costs the M4
     * several instructions a shift). */
    if (mode->bits <= 4u) {
        const int top = 8 * ((int)mode->bits - 1);
        for (int k = 0; k < n; k++) {
            const uint32_t p = nibble[wire[k] >> 4] << nbits | nibble[wire[k] & 0xFu];
            for (int s = top; s >= 0; s -= 8)
                out[w++] = (uint8_t)(p >> s);
        }
    } else {
        for (int k = 0; k < n; k++) {
            uint32_t acc = 0;
            int bits = 0;
            for (int half = 1; half >= 0; half--) {
                acc = (acc << nbits) | nibble[(wire[k] >> (4 * half)) & 0xFu];
                bits += nbits;
                while (bits >= 8) {
                    bits -= 8;
                    out[w++] = (uint8_t)(acc >> bits);
                }
                acc &= (1u << bits) - 1u;
            }
        }
    }
    for (uint32_t k = 0; k < mode->reset_bytes; k++)
        out[w++] = 0;
    return w;
}

void ws2812_init(uint32_t spins)
{
    const int port = FW_LED_PORT, pin = FW_LED_PIN;
    ws_spins = spins;
    REG_SET(RCC_AHB1ENR, (1u << port) | RCC_AHB1ENR_DMA2);
    REG_SET(RCC_APB2ENR, RCC_APB2ENR_SPI1);
    REG_WR(GPIO_MODER(port), (REG_RD(GPIO_MODER(port)) & ~(3u << (2 * pin))) | (2u << (2 * pin)));
    REG_CLR(GPIO_OTYPER(port), 1u << pin);
    REG_SET(GPIO_OSPEEDR(port), 3u << (2 * pin));
    uint32_t afr = pin < 8 ? GPIO_AFRL(port) : GPIO_AFRH(port);
    int shift = 4 * (pin & 7);
    REG_WR(afr, (REG_RD(afr) & ~(0xFu << shift)) | ((uint32_t)FW_LED_AF << shift));
    /* Master, transmit only (one-line bidirectional, output), software slave select, 8 bits,
     * most significant bit first, clock idle low. */
    REG_WR(SPI_CR1, SPI_CR1_MSTR | SPI_CR1_SSM | SPI_CR1_SSI | SPI_CR1_BIDIMODE | SPI_CR1_BIDIOE |
                        (mode->br << SPI_CR1_BR_SHIFT));
    REG_WR(SPI_CR2, SPI_CR2_TXDMAEN);
    REG_SET(SPI_CR1, SPI_CR1_SPE);
    REG_WR(DMA_SCR(FW_DMA_STREAM), 0);
}

int ws2812_idle(void)
{
    return !(REG_RD(DMA_SCR(FW_DMA_STREAM)) & DMA_SCR_EN) && !(REG_RD(SPI_SR) & SPI_SR_BSY);
}

static void clear_flags(void)
{
    /* Streams 0-3 in LIFCR, 4-7 in HIFCR, at bit offsets 0, 6, 16, 22. */
    static const uint8_t offset[4] = {0, 6, 16, 22};
    uint32_t reg = FW_DMA_STREAM < 4 ? DMA_LIFCR : DMA_HIFCR;
    REG_WR(reg, 0x3Du << offset[FW_DMA_STREAM & 3]);
}

int ws2812_send(const uint8_t *wire)
{
    int late = 0;
    if (!ws2812_idle()) {
        uint32_t spins = ws_spins;
        while (!ws2812_idle() && --spins) {
        }
        if (!spins) { /* still running: stop it, send this frame from the start */
            REG_CLR(DMA_SCR(FW_DMA_STREAM), DMA_SCR_EN);
            (void)hw_wait_clear(DMA_SCR(FW_DMA_STREAM), DMA_SCR_EN, ws_spins);
            late = -1;
        }
    }
    int n = ws2812_encode(wire, LED_COUNT * 3, frame_buf);
    clear_flags();
    REG_WR(DMA_SPAR(FW_DMA_STREAM), SPI_DR);
    REG_WR(DMA_SM0AR(FW_DMA_STREAM), (uint32_t)(uintptr_t)frame_buf);
    REG_WR(DMA_SNDTR(FW_DMA_STREAM), (uint32_t)n);
    REG_WR(DMA_SFCR(FW_DMA_STREAM), 0);
    REG_WR(DMA_SCR(FW_DMA_STREAM), ((uint32_t)FW_DMA_CHANNEL << DMA_SCR_CHSEL_SHIFT) |
                                       DMA_SCR_MINC | DMA_SCR_DIR_M2P | (2u << 16));
    REG_SET(DMA_SCR(FW_DMA_STREAM), DMA_SCR_EN);
    return late;
}
