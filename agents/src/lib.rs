//! `shoal-agents` owns what runs on a vehicle: the leader reference and its broadcast, the
//! formation error, the dynamic event trigger (DETM) and the adaptive fault-tolerant controller
//! (DAFTC). Each piece is a sans-IO state machine stepped with the tick it is handed.
