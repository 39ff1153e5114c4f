"""The G1 over Unitree SDK2's low-level DDS topics: messages, CRC, transport, bridge, plant."""
