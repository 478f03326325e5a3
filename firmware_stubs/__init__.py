"""Stage: emulated hardware. One simulated world observed by an emulated STM32 (CRTP over UDP
for real cflib) and an emulated GAP8 (the pulp-dronet JPEG frame stream over TCP), sharing the
GPIO tick clock.

May import: ``schemas`` only. I/O: the two servers and the ground-truth writer; the world,
pilot, camera renderer and clock are pure (checked by import-linter).
"""
