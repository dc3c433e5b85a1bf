"""The Immersion MicroScribe HCI protocol: packets, their parser, configuration, the handshake.

This follows chapter 4 of Immersion's MicroScribe-3D SDK manual.

Session
-------
The host repeatedly sends ASCII ``"IMMC"``; the device echoes ``"IMMC"`` once it has matched
the host's baud rate (it tries 9600, 14400, 19200, 28800, 38400, 57600 and 115200 baud). The
host then sends ``"BEGIN"`` once and the device replies ``"MSCR"`` followed by a NUL byte.
``"E"`` or ``"END"`` ends the session: the device echoes 0xC5 and returns to baud detection.

Command byte
------------
=====  ==================================================================================
bit    meaning
=====  ==================================================================================
7      unused by the host; set in the device's echo of the command (the *marker* bit)
6      special configuration command (see below)
5      timestamp flag: the report carries the 14-bit timestamp
4      reserved
3–2    analog controllers: 00 none, 01 controllers 0–1, 10 controllers 0–3, 11 controllers 0–7
1–0    joint angles: 00 none, 01 angles 0–4, 11 angles 0–5, 10 angles 0–6
=====  ==================================================================================

Examples from the manual: 0xA2 is a timestamped report of angles 0–6; 0x0F reports angles 0–5
and all eight controllers, without a timestamp.

Normal response packet (bit 6 clear)
------------------------------------
All multi-byte values are sent MSB first, seven bits per byte, so that every byte but the first
has its MSB clear:

1. the command byte with bit 7 set — the **only** byte with the MSB set in a normal packet,
   which is what lets the host find packet starts again after damage;
2. the button status (7 bits);
3. if bit 5: the 14-bit timestamp as two bytes, high 7 bits then low 7 bits. It counts ticks
   of ~1.111 ms (900 Hz) and wraps modulo 2**14, about every 18 s;
4. if any controllers: each controller's high 7 bits as one byte, then **one** extra byte with
   the least significant bits of controllers 0–6, controller 0 in the leftmost data bit (bit 6)
   — controller 7's LSB is not sent, so controllers are 8-bit values of which the host sees
   bits 7..1 for controller 7;
5. each angle as two bytes (high 7, low 7): an unsigned 14-bit encoder count. Counts keep
   increasing when a joint turns past a full revolution, so the field wraps modulo 2**14;
   unwrapping is done elsewhere (``tracker.unwrap``).

:func:`packet_length` gives the total length; :func:`encode_packet` / :func:`encode_packets`
build packets and :class:`HciParser` decodes a stream of them.

Configuration commands (bit 6 set)
----------------------------------
The reply starts with the command byte | 0x80; its data are plain 8-bit bytes, not 7-bit
fields, so they can contain bytes with the MSB set. They are therefore **not** parsed by
:class:`HciParser`: a host reads a configuration reply by its known length (or up to the NUL of
a string reply) while no report stream is running.

=====  =======================  ==================================================================
code   command                  reply
=====  =======================  ==================================================================
0xC0   Get Physical Parameters  C0, count (36), 18 big-endian int16: ALPHA0..5 (−32768 = −180°,
                                deg = v·180/32768), A0..5 and D0..5 in thousandths of an inch
0xC2   Home                     C2
0xC4   Set Baud Rate (1 arg)    C4
0xC5   End                      C5
0xC6   Get Max Field Values     C6, buttons, timestamp max (2), 8 controller bytes, extra A/D
                                byte, 6 angle maxima (2 each, = pulses/rev − 1): 25 bytes
0xC8   Product name             C8, NUL-terminated ASCII (``"MicroScribe-3D"``)
0xC9   Product ID               C9, ``"MSCR"``
0xCA   Model name               CA, ``"DX"``
0xCB   Serial number            CB, NUL-terminated ASCII
0xCC   Comment                  CC, ``"Standard"``
0xCD   Parameter format         CD, ``"Format DH0.5"``
0xCE   Firmware version         CE, NUL-terminated ASCII
0xCF   Report Motion (24 args)  CF; the device then sends packets of the given command on its
                                own. Arguments: minimum delay between packets (2 bytes,
                                big-endian, ~1 ms ticks), the command byte to respond with, a
                                button mask, 8 controller minimum changes, 6 angle minimum changes
                                (2 bytes each). All-zero thresholds give a fixed rate set by the
                                delay.
0xD2   Insert Marker (1 arg)    D2, the marker byte
0xD3   Get Extended Params      D3, count (2), big-endian int16 BETA (the manual's table shows
                                C0 as the echo; this module uses D3)
=====  =======================  ==================================================================

No checksum
-----------
HCI has no checksum and no length field. A flipped data bit that keeps the MSB clear yields a
well-formed packet with a wrong value and **cannot be detected**; neither can a lost or extra
MSB-clear byte once the packet has its full length. The parser detects damage only through the
marker bit and packet lengths: a marker byte that arrives before a packet is complete (the
packet was cut short), and a marker byte that is not the header of an expected command.

Modules
-------
:mod:`tracker.hci.packets`
    The command byte and normal report packets (layout, encoders).
:mod:`tracker.hci.parser`
    :class:`HciParser`, the streaming parser of report packets.
:mod:`tracker.hci.config`
    Configuration commands and the codecs of their replies.
:mod:`tracker.hci.session`
    The session strings (:data:`SYNC`, :data:`BEGIN`, ...) and the host's handshake.

Every public name of these modules is importable from ``tracker.hci``.
"""

from tracker.hci.config import (
    CONFIG_ARG_LENGTHS,
    ConfigCommand,
    MaxFields,
    config_reply_length,
    decode_ext_physical_params,
    decode_max_fields,
    decode_physical_params,
    decode_report_motion,
    decode_string_reply,
    encode_ext_physical_params,
    encode_max_fields,
    encode_physical_params,
    encode_report_motion,
    encode_string_reply,
)
from tracker.hci.packets import (
    ANALOG_MASK,
    ANGLE_MASK,
    ANGLE_MODULUS,
    CONFIG_BIT,
    MARKER_BIT,
    MAX_ANGLES,
    MAX_CONTROLLERS,
    RESERVED_BIT,
    TIMESTAMP_BIT,
    TIMESTAMP_HZ,
    TIMESTAMP_MODULUS,
    AnalogSelect,
    AngleSelect,
    angle_count,
    command_byte,
    controller_count,
    encode_packet,
    encode_packets,
    has_timestamp,
    packet_length,
)
from tracker.hci.parser import HciParser
from tracker.hci.session import (
    BAUD_RATES,
    BEGIN,
    BEGIN_REPLY,
    END,
    END_REPLY,
    END_SHORT,
    SYNC,
    handshake,
)

__all__ = [
    "ANALOG_MASK",
    "ANGLE_MASK",
    "ANGLE_MODULUS",
    "BAUD_RATES",
    "BEGIN",
    "BEGIN_REPLY",
    "CONFIG_ARG_LENGTHS",
    "CONFIG_BIT",
    "END",
    "END_REPLY",
    "END_SHORT",
    "MARKER_BIT",
    "MAX_ANGLES",
    "MAX_CONTROLLERS",
    "RESERVED_BIT",
    "SYNC",
    "TIMESTAMP_BIT",
    "TIMESTAMP_HZ",
    "TIMESTAMP_MODULUS",
    "AnalogSelect",
    "AngleSelect",
    "ConfigCommand",
    "HciParser",
    "MaxFields",
    "angle_count",
    "command_byte",
    "config_reply_length",
    "controller_count",
    "decode_ext_physical_params",
    "decode_max_fields",
    "decode_physical_params",
    "decode_report_motion",
    "decode_string_reply",
    "encode_ext_physical_params",
    "encode_max_fields",
    "encode_packet",
    "encode_packets",
    "encode_physical_params",
    "encode_report_motion",
    "encode_string_reply",
    "handshake",
    "has_timestamp",
    "packet_length",
]
