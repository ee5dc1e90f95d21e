//! CAN load cells (CiA 404-style TPDO with net weight) over socketcan, slcan and socketcand.
