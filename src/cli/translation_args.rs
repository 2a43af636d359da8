//! `--translation` and `--fit-residual-mm` of `eval`, `refine-eval` and `run`: which
//! translation the poses whose rotation is the coordinate fit's take, for comparing the choices
//! on one checkpoint (docs/experiments.md, "The fit's translation where the fit is consistent").

use std::sync::Arc;

use burn::tensor::Device;
use clap::ValueEnum;
use morefusion_data::models::ModelSet;
use morefusion_inputs::grids::OccupancyCase;
use morefusion_model::heads::FitTranslation;
use morefusion_predict::network_file::ModelFile;
use morefusion_predict::{Predictor, TranslationSource};

use super::choices::value_name;

/// The translation of a pose whose rotation is the coordinate fit's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TranslationArg {
    /// The network's own choice (MoreFusion: the fit's within 10 mm, else the best point's;
    /// DenseFusion*: the fit's).
    Network,
    /// The most confident point's.
    BestPoint,
    /// The rigid fit's.
    Fit,
    /// The fit's where its median residual is below `--fit-residual-mm`, else the best point's.
    FitWithin,
}

/// The two options, flattened into each command.
#[derive(Debug, Clone, Copy, clap::Args)]
pub struct TranslationArgs {
    /// Translation of the poses whose rotation is the coordinate fit's: network (its own
    /// choice), best-point, fit, or fit-within (the fit's where its median residual is below
    /// --fit-residual-mm). For comparing them on one checkpoint.
    #[arg(long, value_enum, default_value_t = TranslationArg::Network)]
    pub translation: TranslationArg,
    /// The residual bound of `--translation fit-within`, millimetres (default: MoreFusion's,
    /// 10); only with `--translation fit-within`.
    #[arg(long)]
    pub fit_residual_mm: Option<f64>,
}

impl TranslationArgs {
    /// The predictor's setting; a negative or non-finite `--fit-residual-mm` is an error.
    pub fn source(&self) -> anyhow::Result<TranslationSource> {
        if let (Some(mm), false) = (
            self.fit_residual_mm,
            self.translation == TranslationArg::FitWithin,
        ) {
            anyhow::bail!(
                "--fit-residual-mm {mm} without --translation fit-within: the bound is only used \
                 by fit-within (it would be ignored)"
            );
        }
        let mm = super::non_negative("--fit-residual-mm", self.residual_mm())?;
        Ok(match self.translation {
            TranslationArg::Network => TranslationSource::Network,
            TranslationArg::BestPoint => TranslationSource::Set(FitTranslation::BestPoint),
            TranslationArg::Fit => TranslationSource::Set(FitTranslation::Fit),
            TranslationArg::FitWithin => {
                TranslationSource::Set(FitTranslation::FitWithin(mm / 1000.0))
            }
        })
    }

    /// The bound of fit-within, millimetres.
    fn residual_mm(&self) -> f64 {
        self.fit_residual_mm
            .unwrap_or(1000.0 * morefusion_model::morefusion::FIT_RESIDUAL_BOUND_M)
    }

    /// `""` for the network's own translation, else `sep` and the option's value (`-fit`,
    /// `-fit-within-5mm`): for output folder names and titles.
    pub fn suffix(&self, sep: &str) -> String {
        let name = value_name(&self.translation);
        match self.translation {
            TranslationArg::Network => String::new(),
            TranslationArg::FitWithin => format!("{sep}{name}-{}mm", self.residual_mm()),
            _ => format!("{sep}{name}"),
        }
    }
}

/// The predictor of `file`'s network on `device` with the observed grids of one view and the
/// checked `translation` ([`TranslationArgs::source`]): the single-view hypotheses of
/// `refine-eval` and `run`.
pub fn single_view_predictor(
    file: &ModelFile,
    models: Arc<ModelSet>,
    device: &Device,
    translation: TranslationSource,
) -> anyhow::Result<Predictor> {
    let mut p = file
        .predictor(models, OccupancyCase::EmptyNontarget, device)
        .map_err(|e| anyhow::anyhow!(e))?;
    p.translation = translation;
    Ok(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bound given only with fit-within (elsewhere it is refused, tested below).
    fn args(translation: TranslationArg, fit_residual_mm: f64) -> TranslationArgs {
        TranslationArgs {
            translation,
            fit_residual_mm: (translation == TranslationArg::FitWithin).then_some(fit_residual_mm),
        }
    }

    /// Each value maps onto its predictor setting, the bound in metres; a bad bound is refused.
    #[test]
    fn values_map_onto_the_predictors_settings() {
        let set = |t, mm| args(t, mm).source().unwrap();
        assert_eq!(
            set(TranslationArg::Network, 10.0),
            TranslationSource::Network
        );
        assert_eq!(
            set(TranslationArg::BestPoint, 10.0),
            TranslationSource::Set(FitTranslation::BestPoint)
        );
        assert_eq!(
            set(TranslationArg::Fit, 10.0),
            TranslationSource::Set(FitTranslation::Fit)
        );
        assert_eq!(
            set(TranslationArg::FitWithin, 5.0),
            TranslationSource::Set(FitTranslation::FitWithin(0.005))
        );
        let err = args(TranslationArg::FitWithin, -1.0).source().unwrap_err();
        assert!(err.to_string().contains("--fit-residual-mm -1"), "{err}");
        // The bound without fit-within was ignored silently (second probe): now refused.
        let ignored = TranslationArgs {
            translation: TranslationArg::Fit,
            fit_residual_mm: Some(5.0),
        };
        let err = ignored.source().unwrap_err().to_string();
        assert!(err.contains("without --translation fit-within"), "{err}");
        let default = TranslationArgs {
            translation: TranslationArg::FitWithin,
            fit_residual_mm: None,
        };
        assert_eq!(
            default.source().unwrap(),
            TranslationSource::Set(FitTranslation::FitWithin(0.01))
        );
        assert_eq!(args(TranslationArg::Network, 10.0).suffix("-"), "");
        assert_eq!(args(TranslationArg::Fit, 10.0).suffix("-"), "-fit");
        assert_eq!(
            args(TranslationArg::FitWithin, 5.0).suffix(", translation "),
            ", translation fit-within-5mm"
        );
    }
}
