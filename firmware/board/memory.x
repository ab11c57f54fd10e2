/* RP2040 with 2 MiB of QSPI flash (the Pico's and the stock MBot firmware's assumption). */
MEMORY {
    /* The second-stage bootloader: the boot ROM loads these 256 bytes and checks their CRC. */
    BOOT2 : ORIGIN = 0x10000000, LENGTH = 0x100
    FLASH : ORIGIN = 0x10000100, LENGTH = 2048K - 0x100
    RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}

EXTERN(BOOT2_FIRMWARE)

SECTIONS {
    /* Must sit at the very start of flash, where the boot ROM looks for it. */
    .boot2 ORIGIN(BOOT2) :
    {
        KEEP(*(.boot2));
    } > BOOT2
} INSERT BEFORE .text;
