//! The one way Tandem builds and runs GStreamer pipelines: from a textual
//! description, with named `appsrc`/`appsink` ends, errors surfaced from the
//! bus, and the pipeline stopped when its owner drops it.
use gstreamer as gst;
use gstreamer::prelude::*;
use gstreamer_app::{AppSink, AppSrc};
use thiserror::Error;

/// A GStreamer failure, with the pipeline it happened in.
#[derive(Debug, Error)]
pub enum GstError {
    /// GStreamer itself did not initialise (no library, no registry).
    #[error("GStreamer init failed: {0}")]
    Init(String),
    /// The description did not parse, or names an element that is not installed.
    #[error("pipeline `{pipeline}` did not build: {reason}")]
    Parse {
        /// The description.
        pipeline: String,
        /// GStreamer's message.
        reason: String,
    },
    /// An element the code expects by name is not in the pipeline.
    #[error("pipeline `{pipeline}` has no {kind} named `{name}`")]
    MissingElement {
        /// The description.
        pipeline: String,
        /// Element kind expected.
        kind: &'static str,
        /// Element name.
        name: String,
    },
    /// The pipeline refused to change state or posted an error.
    #[error("pipeline `{pipeline}`: {reason}")]
    Runtime {
        /// A short label of the pipeline.
        pipeline: String,
        /// The bus message.
        reason: String,
    },
}

/// Initialises GStreamer once per process.
pub fn init() -> Result<(), GstError> {
    gst::init().map_err(|e| GstError::Init(e.to_string()))
}

/// Whether every element factory in `names` is installed.
pub fn missing_elements(names: &[&str]) -> Vec<String> {
    names
        .iter()
        .filter(|n| gst::ElementFactory::find(n).is_none())
        .map(|n| n.to_string())
        .collect()
}

/// A pipeline that stops (state `Null`) when dropped.
pub struct Pipeline {
    label: String,
    pipeline: gst::Pipeline,
}

impl Pipeline {
    /// Builds a pipeline from `description` (gst-launch syntax); `label`
    /// names it in errors and logs.
    pub fn parse(label: &str, description: &str) -> Result<Self, GstError> {
        init()?;
        let element = gst::parse::launch(description).map_err(|e| GstError::Parse {
            pipeline: description.to_owned(),
            reason: e.to_string(),
        })?;
        let pipeline = element.downcast::<gst::Pipeline>().map_err(|_| GstError::Parse {
            pipeline: description.to_owned(),
            reason: "not a pipeline".into(),
        })?;
        Ok(Self {
            label: label.to_owned(),
            pipeline,
        })
    }

    /// The label given at construction.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// The element named `name`.
    pub fn element(&self, name: &str) -> Result<gst::Element, GstError> {
        self.pipeline.by_name(name).ok_or_else(|| self.missing("element", name))
    }

    /// The `appsrc` named `name`.
    pub fn app_src(&self, name: &str) -> Result<AppSrc, GstError> {
        self.element(name)?
            .downcast::<AppSrc>()
            .map_err(|_| self.missing("appsrc", name))
    }

    /// The `appsink` named `name`.
    pub fn app_sink(&self, name: &str) -> Result<AppSink, GstError> {
        self.element(name)?
            .downcast::<AppSink>()
            .map_err(|_| self.missing("appsink", name))
    }

    fn missing(&self, kind: &'static str, name: &str) -> GstError {
        GstError::MissingElement {
            pipeline: self.label.clone(),
            kind,
            name: name.to_owned(),
        }
    }

    /// Sets the pipeline playing.
    pub fn play(&self) -> Result<(), GstError> {
        self.pipeline
            .set_state(gst::State::Playing)
            .map(|_| ())
            .map_err(|_| self.runtime_error("refused to play"))
    }

    fn runtime_error(&self, fallback: &str) -> GstError {
        let reason = self.take_error().unwrap_or_else(|| fallback.to_owned());
        GstError::Runtime {
            pipeline: self.label.clone(),
            reason,
        }
    }

    /// The first error message waiting on the bus, if any (warnings are logged).
    pub fn take_error(&self) -> Option<String> {
        let bus = self.pipeline.bus()?;
        while let Some(msg) = bus.pop_filtered(&[gst::MessageType::Error, gst::MessageType::Warning]) {
            match msg.view() {
                gst::MessageView::Error(e) => {
                    let src = msg.src().map(|s| s.name().to_string()).unwrap_or_default();
                    return Some(format!("{src}: {} ({:?})", e.error(), e.debug()));
                }
                gst::MessageView::Warning(w) => {
                    tracing::warn!(pipeline = %self.label, "{}", w.error());
                }
                _ => {}
            }
        }
        None
    }

    /// Fails with the first bus error, if one was posted.
    pub fn check(&self) -> Result<(), GstError> {
        match self.take_error() {
            Some(reason) => Err(GstError::Runtime {
                pipeline: self.label.clone(),
                reason,
            }),
            None => Ok(()),
        }
    }

    /// Pushes `data` as one buffer into `src` (an appsrc of this pipeline),
    /// failing with the pipeline's first bus error or the push's flow error.
    pub fn push(&self, src: &AppSrc, data: Vec<u8>) -> Result<(), GstError> {
        self.check()?;
        src.push_buffer(gst::Buffer::from_mut_slice(data))
            .map(|_| ())
            .map_err(|e| GstError::Runtime {
                pipeline: self.label.clone(),
                reason: format!("push: {e:?}"),
            })
    }

    /// The underlying pipeline (for properties the helpers do not cover).
    pub fn inner(&self) -> &gst::Pipeline {
        &self.pipeline
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        let _ = self.pipeline.set_state(gst::State::Null);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_elements_are_named_in_the_error() {
        let err = Pipeline::parse("t", "videotestsrc ! no_such_element_xyz ! fakesink")
            .err()
            .unwrap();
        assert!(err.to_string().contains("no_such_element_xyz"), "{err}");
        assert_eq!(
            missing_elements(&["fakesink", "no_such_element_xyz"]),
            vec!["no_such_element_xyz"]
        );
    }

    #[test]
    fn app_ends_are_found_by_name() {
        let p = Pipeline::parse("t", "appsrc name=src ! fakesink name=sink").unwrap();
        assert!(p.app_src("src").is_ok());
        assert!(matches!(p.app_sink("sink"), Err(GstError::MissingElement { .. })));
        assert!(matches!(p.app_src("nope"), Err(GstError::MissingElement { .. })));
    }
}
