/* SCuM-3C memory map (PisterLab/scum-test-code):
 * - code runs from the 64 kB instruction SRAM at 0x0000_0000, loaded by the bootloader
 *   (the Keil projects' IROM1 = 0x0, 0x10000, e.g. scm_v3c/applications/freq_sweep_lc_count/
 *   freq_sweep_lc_count.uvprojx, OCR_RVCT4);
 * - data in the 64 kB data SRAM at AHB_DATAMEM_BASE 0x2000_0000 (scm_v3c/Memory_Map.h; the same
 *   projects' IRAM1 = 0x20000000, 0x10000, OCR_RVCT9).
 * cortex-m-rt names the code region FLASH even though it is SRAM here.
 * The startup code of scm_v3c/cm0dsasm.s reserves 2 kB of stack; cortex-m-rt puts the stack at
 * the top of RAM and this program uses no heap. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 64K
  RAM   : ORIGIN = 0x20000000, LENGTH = 64K
}
