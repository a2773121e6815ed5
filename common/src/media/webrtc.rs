//! The WebRTC codec set and peer-connection options both ends share, so the
//! vehicle's offer and the tower's answer agree by construction.
//!
//! Video payload types are fixed (H.264 102, VP8 96, Opus 111) so the tower's
//! GStreamer depayloader caps can be written before the first packet arrives.
use rtc::peer_connection::configuration::media_engine::{MediaEngine, MIME_TYPE_H264, MIME_TYPE_OPUS, MIME_TYPE_VP8};
use rtc::rtp_transceiver::rtp_sender::{RTCRtpCodec, RTCRtpCodecParameters, RtpCodecKind};
use serde::Deserialize;

/// Video codec on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum VideoCodec {
    /// H.264 constrained baseline, packetization mode 1 (x264 zerolatency).
    #[default]
    H264,
    /// VP8 (libvpx realtime).
    Vp8,
}

impl VideoCodec {
    /// RTP payload type.
    pub fn payload_type(self) -> u8 {
        match self {
            VideoCodec::H264 => 102,
            VideoCodec::Vp8 => 96,
        }
    }

    /// GStreamer RTP encoding name.
    pub fn encoding_name(self) -> &'static str {
        match self {
            VideoCodec::H264 => "H264",
            VideoCodec::Vp8 => "VP8",
        }
    }

    /// The codec as the media engine and the tracks name it.
    pub fn parameters(self) -> RTCRtpCodecParameters {
        let (mime, fmtp) = match self {
            VideoCodec::H264 => (
                MIME_TYPE_H264,
                "level-asymmetry-allowed=1;packetization-mode=1;profile-level-id=42e01f",
            ),
            VideoCodec::Vp8 => (MIME_TYPE_VP8, ""),
        };
        RTCRtpCodecParameters {
            rtp_codec: RTCRtpCodec {
                mime_type: mime.to_owned(),
                clock_rate: 90_000,
                channels: 0,
                sdp_fmtp_line: fmtp.to_owned(),
                rtcp_feedback: vec![],
            },
            payload_type: self.payload_type(),
        }
    }
}

/// Opus RTP payload type.
pub const OPUS_PAYLOAD_TYPE: u8 = 111;
/// Opus clock rate and channel count on the wire (RFC 7587: always 48 kHz/2).
pub const OPUS_CLOCK_RATE_HZ: u32 = 48_000;

/// The Opus codec parameters.
pub fn opus_parameters() -> RTCRtpCodecParameters {
    RTCRtpCodecParameters {
        rtp_codec: RTCRtpCodec {
            mime_type: MIME_TYPE_OPUS.to_owned(),
            clock_rate: OPUS_CLOCK_RATE_HZ,
            channels: 2,
            sdp_fmtp_line: "minptime=10;useinbandfec=1".to_owned(),
            rtcp_feedback: vec![],
        },
        payload_type: OPUS_PAYLOAD_TYPE,
    }
}

/// A media engine with exactly `video` and Opus registered.
pub fn media_engine(video: VideoCodec) -> Result<MediaEngine, webrtc::error::Error> {
    let mut m = MediaEngine::default();
    m.register_codec(video.parameters(), RtpCodecKind::Video)?;
    m.register_codec(opus_parameters(), RtpCodecKind::Audio)?;
    Ok(m)
}

/// Peer-connection settings both ends use: no mDNS. Candidates carry plain
/// IP addresses (the vehicle and tower know each other's networks), and an
/// mDNS socket needs a multicast route, which cellular modems and test
/// namespaces often lack (the bind then fails with ENODEV).
pub fn setting_engine() -> rtc::peer_connection::configuration::setting_engine::SettingEngine {
    rtc::peer_connection::configuration::setting_engine::SettingEngineBuilder::new()
        .with_multicast_dns_mode(rtc::ice::mdns::MulticastDnsMode::Disabled)
        .build()
}

/// The local description once ICE gathering has completed (the peer's event
/// handler sets `gathered` on `RTCIceGatheringState::Complete`): the SDP to
/// send, with every candidate in it.
pub async fn gathered_local_sdp(
    pc: &dyn webrtc::peer_connection::PeerConnection,
    mut gathered: tokio::sync::watch::Receiver<bool>,
    wait: std::time::Duration,
) -> Result<String, String> {
    if !*gathered.borrow() {
        match tokio::time::timeout(wait, gathered.wait_for(|g| *g)).await {
            Ok(Ok(_)) => {}
            _ => return Err(format!("ICE gathering did not complete within {wait:?}")),
        }
    }
    pc.local_description()
        .await
        .map(|d| d.sdp)
        .ok_or_else(|| "no local description after gathering".to_owned())
}

/// A media engine accepting every video codec Tandem sends, and Opus (the
/// answering side: whatever the vehicle offers).
pub fn receiving_media_engine() -> Result<MediaEngine, webrtc::error::Error> {
    let mut m = MediaEngine::default();
    for v in [VideoCodec::H264, VideoCodec::Vp8] {
        m.register_codec(v.parameters(), RtpCodecKind::Video)?;
    }
    m.register_codec(opus_parameters(), RtpCodecKind::Audio)?;
    Ok(m)
}

/// The codec of a negotiated video MIME type (`video/H264`, case-insensitive).
pub fn video_codec_of_mime(mime: &str) -> Option<VideoCodec> {
    if mime.eq_ignore_ascii_case(MIME_TYPE_H264) {
        Some(VideoCodec::H264)
    } else if mime.eq_ignore_ascii_case(MIME_TYPE_VP8) {
        Some(VideoCodec::Vp8)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_types_are_distinct_and_engines_build() {
        assert_ne!(VideoCodec::H264.payload_type(), VideoCodec::Vp8.payload_type());
        assert_ne!(VideoCodec::H264.payload_type(), OPUS_PAYLOAD_TYPE);
        media_engine(VideoCodec::H264).unwrap();
        media_engine(VideoCodec::Vp8).unwrap();
        receiving_media_engine().unwrap();
        assert_eq!(video_codec_of_mime("video/h264"), Some(VideoCodec::H264));
        assert_eq!(video_codec_of_mime("audio/opus"), None);
    }
}
