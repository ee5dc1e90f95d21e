//! Mettler Toledo MT-SICS balances over serial ports and TCP.
