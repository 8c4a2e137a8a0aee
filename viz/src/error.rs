//! Errors of visualisation.

/// What went wrong while rendering.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// No graphics adapter could be created: the message names what is missing.
    #[error("no graphics adapter: {0}")]
    NoAdapter(String),
    /// The adapter refused to create a device, or the GPU work failed.
    #[error("graphics device: {0}")]
    Device(String),
    /// An invalid configuration or argument.
    #[error("visualisation: {0}")]
    Config(String),
    /// Reading a recording failed.
    #[error("recording: {0}")]
    Record(#[from] haptix::Error),
    /// A file could not be written or created (path, cause).
    #[error("{0}: {1}")]
    Io(String, #[source] std::io::Error),
    /// PNG encoding failed (path, cause).
    #[error("{0}: PNG: {1}")]
    Png(String, String),
}

/// The result of visualisation calls.
pub type Result<T> = std::result::Result<T, VizError>;
