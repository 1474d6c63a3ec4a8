//! The crate's errors.

/// Why a scene could not be written, compiled or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The scene description is inconsistent (sizes, non-finite values, unknown links).
    #[error("MuJoCo scene: {0}")]
    Scene(String),
    /// MuJoCo refused the model (its compiler's message).
    #[error("MuJoCo could not compile the scene: {0}")]
    Compile(String),
    /// The model lacks a joint, actuator or body the platform needs.
    #[error("MuJoCo model: no {kind} named '{name}'")]
    Missing {
        /// What kind of element.
        kind: &'static str,
        /// Its name.
        name: String,
    },
    /// A hand document's mesh file is not there and the mapping gives no substitute geoms.
    #[error(
        "MuJoCo hand: mesh '{mesh}' (file {file}) of body '{body}' is missing and the mapping gives body '{body}' no substitute capsules"
    )]
    MissingMesh {
        /// The mesh asset's name.
        mesh: String,
        /// Its file.
        file: String,
        /// The body whose geom uses it.
        body: String,
    },
    /// A command of the wrong length or with a non-finite value (refused; nothing changed).
    #[error("MuJoCo: refused {0}")]
    Command(String),
    /// The simulation became unstable (a non-finite state); MuJoCo's warning, if any.
    #[error("MuJoCo simulation diverged at t = {time:.4} s: {message}")]
    Diverged {
        /// Simulated time (s).
        time: f64,
        /// What was found.
        message: String,
    },
}

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
