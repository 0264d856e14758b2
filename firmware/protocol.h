/* Generated from rig/protocol.json by rig.protocol.firmware_header(); do not edit. */
#ifndef INTERREALITY_PROTOCOL_H
#define INTERREALITY_PROTOCOL_H
#define IRR_PROTOCOL_VERSION 1
#define IRR_BAUD 115200UL
#define IRR_MAX_LINE 64
#define IRR_WATCHDOG_SAMPLES 5
#define IRR_DT_US_MIN 1000UL
#define IRR_DT_US_MAX 250000UL
#define IRR_E_UNKNOWN_COMMAND 1
#define IRR_E_BAD_FIELD 2
#define IRR_E_NOT_STARTED 3
#endif
