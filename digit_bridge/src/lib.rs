//! digit_bridge
