"""Stage: emulated hardware: one simulated world observed by an emulated STM32 (CRTP over UDP) and
GAP8 (JPEG frame stream over TCP) sharing the GPIO tick clock. Imports ``schemas`` only."""
