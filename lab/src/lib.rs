//! The lab: what Shoal measures about itself and about the paper, apart from the product code
//! it calls. `shoal bench …` ([`bench`]), `shoal sweep` ([`sweep`]; its shards and
//! `shoal sweep-merge`: [`shard`]) and `shoal reproduce` ([`reproduce`]) only run scenarios
//! through the engines and read what they record; nothing in the product modules depends on
//! them.

pub mod bench;
pub mod cli;
pub mod reproduce;
pub mod shard;
pub mod sweep;
