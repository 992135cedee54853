//! Dense layers as both shaders read them: a record of `LAYER_WORDS` words per layer
//! and its weights, widened to f32 (row-major, or column-major for the light
//! encoder's first layer), with its bias after them.

use nbf_runtime::format::{Activation, Matrix};

use crate::GpuError;
use crate::contract::{NO_BIAS, activation_code};

/// Layer records (`words`) and the f32 weights and biases they point into.
#[derive(Default)]
pub(crate) struct Layers {
    pub(crate) words: Vec<u32>,
    pub(crate) weights: Vec<f32>,
}

impl Layers {
    /// Appends the layer of columns `start .. start + inputs` of `m`, with `bias`
    /// (or none) and `activation`.
    pub(crate) fn push(
        &mut self,
        inputs: usize,
        m: &Matrix<'_>,
        start: usize,
        bias: Option<&[f32]>,
        activation: Activation,
    ) -> Result<(), GpuError> {
        self.push_as(inputs, m, start, bias, activation, false)
    }

    /// [`Layers::push`] of all of `m`'s columns, its weights column-major (input k's
    /// at `offset + k * outputs`).
    pub(crate) fn push_transposed(
        &mut self,
        m: &Matrix<'_>,
        bias: Option<&[f32]>,
        activation: Activation,
    ) -> Result<(), GpuError> {
        self.push_as(m.cols, m, 0, bias, activation, true)
    }

    fn push_as(
        &mut self,
        inputs: usize,
        m: &Matrix<'_>,
        start: usize,
        bias: Option<&[f32]>,
        activation: Activation,
        transposed: bool,
    ) -> Result<(), GpuError> {
        let offset = self.weights.len();
        let mut row = vec![0f32; inputs];
        self.weights.resize(offset + m.rows * inputs, 0.0);
        for r in 0..m.rows {
            m.row_segment_into(r, start, &mut row).ok_or(GpuError::Unsupported("a layer of another shape"))?;
            for (k, &w) in row.iter().enumerate() {
                let at = if transposed { k * m.rows + r } else { r * inputs + k };
                self.weights[offset + at] = w;
            }
        }
        let offset = offset as u32;
        let bias_offset = match bias {
            Some(b) => {
                let at = self.weights.len() as u32;
                self.weights.extend_from_slice(b);
                at
            }
            None => NO_BIAS,
        };
        let (code, slope) = activation_code(activation);
        self.words.extend_from_slice(&[inputs as u32, m.rows as u32, offset, bias_offset, code, f32::to_bits(slope)]);
        Ok(())
    }
}
