/* QEMU `mps2-an386` (ARM MPS2 with the AN386 FPGA image, Cortex-M4): ZBT SSRAM1 at 0x00000000 holds the
   code (QEMU loads the ELF there and boots from the vector table at 0), ZBT SSRAM2/3 at 0x20000000 is data.
   Both are 4 MiB (QEMU hw/arm/mps2.c). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
