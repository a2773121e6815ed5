//! Media contracts shared by the vehicle's senders and the tower's
//! receivers: the latency pixel code, the WebRTC codec set and the
//! GStreamer helpers.
pub mod gst;
pub mod pixel_code;
pub mod webrtc;
