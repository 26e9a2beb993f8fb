/* QEMU mps2-an386 (Cortex-M4F): 4 MiB at 0x0 (code), 4 MiB SRAM at 0x20000000. A real part
   is far smaller; the measured footprint is reported against a 64 KiB flash / 16 KiB RAM
   budget, not against these. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
