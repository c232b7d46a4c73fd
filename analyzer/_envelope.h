/* Written by dissectors/envelope.py c_header(); tests/test_envelope.py holds it to it. */
#define SS_COMMAND_0 0x12
#define SS_COMMAND_1 0x4C
#define SS_RESPONSE_0 0x05
#define SS_RESPONSE_1 0x1C
#define SS_HEAD 4
#define SS_MODULUS 256
#define SS_OVERHEAD 5
#define SS_BROADCAST 0xFF
